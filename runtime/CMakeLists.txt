# libnmrt: the runtime every generated simulator links against.
include(GNUInstallDirs)

add_library(nmrt STATIC
  src/status.c
  src/text.c
  src/units.c
  src/stimuli.c
  src/sim.c
  src/solver.c
  src/delay.c
  src/csv.c
  src/cli.c
)
add_library(nm::rt ALIAS nmrt)
target_include_directories(nmrt PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_compile_options(nmrt PRIVATE -Wall -Wextra -Werror)
target_link_libraries(nmrt PUBLIC
  SUNDIALS::cvode_shared
  SUNDIALS::nvecserial_shared
  SUNDIALS::sunlinsoldense_shared
  SUNDIALS::sunmatrixdense_shared
  m)
set_target_properties(nmrt PROPERTIES POSITION_INDEPENDENT_CODE ON)

install(TARGETS nmrt ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(FILES include/nm/nm.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/nm)

# nmrt-link.txt: one line of flags for linking a generated model against this
# build of libnmrt from outside CMake (`nmc build` reads it). The library
# names are those of Debian's libsundials-dev 6.4; the sanitizer flags must
# follow the library when it was built with them.
set(_nmrt_sanitize "")
if(NM_SANITIZE)
  set(_nmrt_sanitize "-fsanitize=address,undefined ")
endif()
file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/nmrt-link.txt CONTENT
  "${_nmrt_sanitize}-I${CMAKE_CURRENT_SOURCE_DIR}/include $<TARGET_FILE:nmrt> -lsundials_cvode -lsundials_nvecserial -lsundials_sunlinsoldense -lsundials_sunmatrixdense -lm\n")

# The same line for an installed libnmrt, written at install time so that
# `cmake --install --prefix P` gets P; `nmc build` looks in <prefix>/share/nm.
set(_nmrt_libs "-lsundials_cvode -lsundials_nvecserial -lsundials_sunlinsoldense -lsundials_sunmatrixdense -lm")
install(CODE "
  file(WRITE \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/share/nm/nmrt-link.txt\"
       \"${_nmrt_sanitize}-I\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_INCLUDEDIR} \${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_LIBDIR}/$<TARGET_FILE_NAME:nmrt> ${_nmrt_libs}\\n\")
  message(STATUS \"Installing: \$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/share/nm/nmrt-link.txt\")
")
