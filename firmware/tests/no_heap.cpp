// Counts every global allocation, so tests can show a kernel allocates nothing
// (GoogleTest itself allocates, so aborting is not an option).
#include <cstdlib>
#include <new>

#include "tests/no_heap.hpp"

namespace fh::test {
unsigned long g_allocations = 0;  // NOLINT: test-only global
}

void* operator new(std::size_t n) {
  ++fh::test::g_allocations;
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  std::abort();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
