#pragma once

namespace fh::test {
extern unsigned long g_allocations;  // global operator new calls so far (tests/no_heap.cpp)
}
