#!/bin/sh
# Refuse an MCU image that pulled in floating point (soft-float helpers of
# libgcc: __aeabi_f*/__aeabi_d*, __addsf3 ...) or the heap (sbrk).
set -eu
nm=$1
image=$2
bad=$("$nm" "$image" | awk '{print $NF}' |
      grep -E '^(__aeabi_[fd](add|sub|mul|div|cmp.*|2.*)|__aeabi_[ui]?l?2[fd]|__(add|sub|mul|div)[sd]f3|_sbrk|_sbrk_r)$' || true)
if [ -n "$bad" ]; then
  echo "$image: floating point or heap in the MCU image: $bad" >&2
  exit 1
fi
