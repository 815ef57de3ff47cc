# Third-party C for the MCU build, compiled from Debian's source packages
# (fetch_deps.sh unpacks them under the build directory; nothing is copied
# into the repository): nanopb 0.4.7's runtime, the version of the generator
# the build uses, without PB_ENABLE_MALLOC (Debian's x86 library has it; the
# device messages need no allocation), and mbedtls 2.28.3's SHA-256 with a
# configuration that enables nothing else (mbedtls_config.h).
set(FH_MPS2_DEPS ${CMAKE_BINARY_DIR}/deps)
if(NOT EXISTS ${FH_MPS2_DEPS}/nanopb/pb_decode.c OR NOT EXISTS ${FH_MPS2_DEPS}/mbedtls/library/sha256.c)
  execute_process(COMMAND sh ${CMAKE_CURRENT_LIST_DIR}/fetch_deps.sh ${FH_MPS2_DEPS}
                  RESULT_VARIABLE fh_fetch)
  if(NOT fh_fetch EQUAL 0)
    message(FATAL_ERROR "fetching nanopb and mbedtls sources failed (platform/mps2/fetch_deps.sh)")
  endif()
endif()

set(FH_NANOPB_SRC ${FH_MPS2_DEPS}/nanopb)
add_library(fh_nanopb STATIC ${FH_NANOPB_SRC}/pb_common.c ${FH_NANOPB_SRC}/pb_encode.c
            ${FH_NANOPB_SRC}/pb_decode.c)
target_include_directories(fh_nanopb SYSTEM PUBLIC ${FH_NANOPB_SRC})
add_library(nanopb::protobuf-nanopb-static ALIAS fh_nanopb)

set(FH_MBEDTLS_SRC ${FH_MPS2_DEPS}/mbedtls)
add_library(fh_mbedtls_sha256 STATIC ${FH_MBEDTLS_SRC}/library/sha256.c
            ${FH_MBEDTLS_SRC}/library/platform_util.c)
target_include_directories(fh_mbedtls_sha256 SYSTEM PUBLIC ${FH_MBEDTLS_SRC}/include
                           ${CMAKE_CURRENT_LIST_DIR}/mbedtls)
target_compile_definitions(fh_mbedtls_sha256 PUBLIC MBEDTLS_CONFIG_FILE="fh_mbedtls_config.h")
set(MBEDTLS_INCLUDE_DIR ${FH_MBEDTLS_SRC}/include)
set(MBEDCRYPTO_LIBRARY fh_mbedtls_sha256)
