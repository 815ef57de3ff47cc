/* mbedtls configuration of the MCU build: SHA-256 only (the factory unlock's
 * HMAC and the calibration's factory digest, firmware/device/unlock.hpp), no
 * platform layer, no heap, no file system. */
#ifndef FH_MBEDTLS_CONFIG_H
#define FH_MBEDTLS_CONFIG_H

#define MBEDTLS_SHA256_C
#define MBEDTLS_SHA256_SMALLER /* the rolled loop: ~1 KB less flash */

#include "mbedtls/check_config.h"

#endif
