# cmake -DSOURCE_DIR=... -DOUT=... -DVERSION=... -DGIT=... -P build_info.cmake:
# writes OUT (build_info.cpp) with the project version and the source
# revision (git describe --always --dirty; "unknown" when there is no git or
# no checkout, e.g. a tarball build). Run on every build; configure_file
# leaves OUT untouched when its text is unchanged, so nothing is recompiled.
set(FH_BUILD_ID "unknown")
if(GIT)
  execute_process(COMMAND ${GIT} -C ${SOURCE_DIR} describe --always --dirty
                  OUTPUT_VARIABLE described RESULT_VARIABLE rc ERROR_QUIET
                  OUTPUT_STRIP_TRAILING_WHITESPACE)
  if(rc EQUAL 0 AND NOT described STREQUAL "")
    set(FH_BUILD_ID "${described}")
  endif()
endif()
# DeviceInfo.build_id holds 47 characters (device.options).
string(SUBSTRING "${FH_BUILD_ID}" 0 47 FH_BUILD_ID)
set(FH_VERSION "${VERSION}")
configure_file(${CMAKE_CURRENT_LIST_DIR}/build_info.cpp.in ${OUT} @ONLY)
