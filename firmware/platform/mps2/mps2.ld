/* QEMU mps2-an386 (Cortex-M4, AN386): code and read-only data in ZBT SSRAM1
 * at 0 (the board's "flash", where the vector table sits at reset), data and
 * stack in ZBT SSRAM2/3 at 0x20000000. The regions are the board's 4 MB each;
 * the budgets (192 KiB flash, RAM) are reported by make bench, not enforced here. */
ENTRY(Reset_Handler)

MEMORY
{
  FLASH (rx)  : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

STACK_BYTES = 64K;  /* Device::handle needs ~50 KB (README.md, "Stack") */

SECTIONS
{
  .text :
  {
    KEEP(*(.isr_vector))
    *(.text .text.*)
    *(.rodata .rodata.*)
    . = ALIGN(4);
    __init_array_start = .;
    KEEP(*(SORT(.init_array.*)))
    KEEP(*(.init_array))
    __init_array_end = .;
  } > FLASH

  .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH

  /* The main stack first, at the bottom of RAM: an overflow runs into
   * unmapped addresses below 0x20000000 and faults (exit code 4) instead of
   * overwriting static data. Painted at reset for its high-water mark
   * (board.hpp, stack_high_water). */
  .stack (NOLOAD) : ALIGN(8)
  {
    __stack_bottom = .;
    . += STACK_BYTES;
    __stack_top = .;
  } > RAM

  .data : ALIGN(4)
  {
    __data_start = .;
    *(.data .data.*)
    . = ALIGN(4);
    __data_end = .;
  } > RAM AT > FLASH
  __data_load = LOADADDR(.data);

  .bss (NOLOAD) : ALIGN(4)
  {
    __bss_start = .;
    *(.bss .bss.* COMMON)
    . = ALIGN(4);
    __bss_end = .;
  } > RAM

}
