# QEMU mps2-an386 images (README.md here), built from the same libraries as x86:
#   fiberhand-mps2.elf  the device: the link on UART0, the calibration flash a host file
#   fh_mps2_tests.elf   the on-target test runner ("N passed, N failed")
#   fh_mps2_bench.elf   an FHRP session through the pipeline: poses (FHPO, as
#                       fh_replay writes them) and instructions per frame and stage
add_library(fh_mps2_board STATIC board.cpp startup.cpp semihost_flash.cpp)
target_include_directories(fh_mps2_board PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(fh_mps2_board PUBLIC fh_store)
target_compile_options(fh_mps2_board PRIVATE ${FH_FIRMWARE_FLAGS})

set(FH_MPS2_LD ${CMAKE_CURRENT_SOURCE_DIR}/mps2.ld)
# Any use of the heap is a link error: the wrapped names have no definition.
set(FH_NO_HEAP_LINK -Wl,--wrap=malloc,--wrap=free,--wrap=calloc,--wrap=realloc,--wrap=_malloc_r,--wrap=_free_r)

function(fh_mps2_image name)
  add_executable(${name} ${ARGN})
  set_target_properties(${name} PROPERTIES SUFFIX .elf LINK_DEPENDS ${FH_MPS2_LD})
  target_compile_options(${name} PRIVATE ${FH_FIRMWARE_FLAGS})
  target_link_options(${name} PRIVATE -T${FH_MPS2_LD} ${FH_NO_HEAP_LINK}
                      -Wl,-Map=$<TARGET_FILE_DIR:${name}>/${name}.map)
  # The pipeline is integer-only: a soft-float helper in the image is an error.
  add_custom_command(TARGET ${name} POST_BUILD
    COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/check_image.sh ${CMAKE_NM} $<TARGET_FILE:${name}>
    VERBATIM)
endfunction()

fh_mps2_image(fiberhand-mps2 device_main.cpp)
target_link_libraries(fiberhand-mps2 PRIVATE fh_device fh_mps2_board fh_build_info)

fh_mps2_image(fh_mps2_tests test_main.cpp)
target_link_libraries(fh_mps2_tests PRIVATE fh_device fh_mps2_board)

fh_mps2_image(fh_mps2_bench bench_main.cpp)
target_link_libraries(fh_mps2_bench PRIVATE fh_pipeline fh_mps2_board)
