# libnmrt: the runtime every generated simulator links against.
include(GNUInstallDirs)

# LCM message types (lcm/*.lcm, package nm), generated at build time by
# lcm-gen: C for the runtime into build/lcm/c, Python for tools/nm-monitor and
# the tests into build/lcm/python. lcm-gen's C has warnings under -Wall
# -Wextra, so it is an object library of its own, without -Werror.
find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
pkg_check_modules(LCM REQUIRED IMPORTED_TARGET lcm)
# jansson (libjansson-dev) parses the --params JSON.
pkg_check_modules(JANSSON REQUIRED IMPORTED_TARGET jansson)
# GSL: the regularised incomplete gamma functions (special.c).
pkg_check_modules(GSL REQUIRED IMPORTED_TARGET gsl)
find_program(NM_LCM_GEN lcm-gen REQUIRED)
file(GLOB nm_lcm_types CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/lcm/*.lcm)
set(nm_lcm_c_dir ${CMAKE_BINARY_DIR}/lcm/c)
set(nm_lcm_py_dir ${CMAKE_BINARY_DIR}/lcm/python)
set(nm_lcm_c "")
set(nm_lcm_out "")
foreach(type ${nm_lcm_types})
  get_filename_component(stem ${type} NAME_WE)
  list(APPEND nm_lcm_c ${nm_lcm_c_dir}/nm_${stem}.c)
  list(APPEND nm_lcm_out ${nm_lcm_c_dir}/nm_${stem}.c ${nm_lcm_c_dir}/nm_${stem}.h
       ${nm_lcm_py_dir}/nm/${stem}.py)
endforeach()
add_custom_command(OUTPUT ${nm_lcm_out}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${nm_lcm_c_dir} ${nm_lcm_py_dir}
  COMMAND ${NM_LCM_GEN} -c --c-cpath ${nm_lcm_c_dir} --c-hpath ${nm_lcm_c_dir} ${nm_lcm_types}
  COMMAND ${NM_LCM_GEN} -p --ppath ${nm_lcm_py_dir} ${nm_lcm_types}
  DEPENDS ${nm_lcm_types}
  COMMENT "lcm-gen: nm message types (C and Python)")
add_library(nm_lcmtypes OBJECT ${nm_lcm_c})
target_include_directories(nm_lcmtypes PUBLIC $<BUILD_INTERFACE:${nm_lcm_c_dir}>)
target_link_libraries(nm_lcmtypes PUBLIC PkgConfig::LCM)
set_target_properties(nm_lcmtypes PROPERTIES POSITION_INDEPENDENT_CODE ON)

add_library(nmrt STATIC
  src/status.c
  src/text.c
  src/expand.c
  src/jacobian.c
  src/pade_jacobian.c
  src/sparse.c
  src/units.c
  src/stimuli.c
  src/special.c
  src/sim.c
  src/solver.c
  src/stepper.c
  src/system.c
  src/delay.c
  src/analysis.c
  src/optimise.c
  src/lapack.c
  src/cli_analysis.c
  src/csv.c
  src/number_text.cc
  src/npy.c
  src/rows.c
  src/cli.c
  src/lcm_sink.c
  src/lcm_cli.c
  $<TARGET_OBJECTS:nm_lcmtypes>
)
add_library(nm::rt ALIAS nmrt)
target_include_directories(nmrt PUBLIC
  $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
  $<INSTALL_INTERFACE:include>)
target_compile_options(nmrt PRIVATE -Wall -Wextra -Werror)
# The C++ shim needs neither exceptions nor RTTI, so that a C link with
# libsupc++ (for double-conversion's function-local statics) is all it takes.
target_compile_options(nmrt PRIVATE $<$<COMPILE_LANGUAGE:CXX>:-fno-exceptions -fno-rtti>)
# nm_runtime_version(): the project's version (compiler/nmc/__init__.py).
target_compile_definitions(nmrt PRIVATE NM_RUNTIME_VERSION="${PROJECT_VERSION}")
target_include_directories(nmrt PUBLIC $<BUILD_INTERFACE:${nm_lcm_c_dir}>)
add_dependencies(nmrt nm_lcmtypes)
# LAPACKE is loaded at run time (lapack.c): linking it slows every start.
find_path(NM_LAPACKE_INCLUDE lapacke.h REQUIRED)
# double-conversion (libdouble-conversion-dev) writes the CSV numbers; its
# static library, so that no simulator loads libstdc++ at start.
find_path(NM_DOUBLE_CONVERSION_INCLUDE double-conversion/double-to-string.h REQUIRED)
find_library(NM_DOUBLE_CONVERSION NAMES libdouble-conversion.a REQUIRED)
target_include_directories(nmrt PRIVATE ${NM_DOUBLE_CONVERSION_INCLUDE})
target_link_libraries(nmrt PUBLIC
  SUNDIALS::cvode_shared
  SUNDIALS::arkode_shared
  SUNDIALS::kinsol_shared
  ${CMAKE_DL_LIBS}
  Threads::Threads
  NLopt::nlopt
  SUNDIALS::nvecserial_shared
  SUNDIALS::sunlinsoldense_shared
  SUNDIALS::sunmatrixdense_shared
  SUNDIALS::sunlinsolklu_shared
  SUNDIALS::sunmatrixsparse_shared
  PkgConfig::LCM
  PkgConfig::JANSSON
  PkgConfig::GSL
  ${NM_DOUBLE_CONVERSION}
  supc++
  m)
set_target_properties(nmrt PROPERTIES POSITION_INDEPENDENT_CODE ON)

install(TARGETS nmrt EXPORT nmrtTargets ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(FILES include/nm/nm.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/nm)
# find_package(nmrt): the imported target nm::nmrt, its dependencies found
# again by nmrtConfig.cmake as this file finds them.
install(EXPORT nmrtTargets NAMESPACE nm:: DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/nmrt)
include(CMakePackageConfigHelpers)
configure_package_config_file(${CMAKE_CURRENT_SOURCE_DIR}/nmrtConfig.cmake.in
  ${CMAKE_CURRENT_BINARY_DIR}/nmrtConfig.cmake INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/nmrt)
write_basic_package_version_file(${CMAKE_CURRENT_BINARY_DIR}/nmrtConfigVersion.cmake
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/nmrtConfig.cmake ${CMAKE_CURRENT_BINARY_DIR}/nmrtConfigVersion.cmake
  DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/nmrt)

# nmrt-link.txt: one line of flags for linking a generated model against this
# build of libnmrt from outside CMake (`nmc build` reads it). The library
# names are those of Debian's libsundials-dev 6.4; the sanitizer flags must
# follow the library when it was built with them.
# LCM's, jansson's and GSL's flags as pkg-config gives them (-llcm and glib's,
# -ljansson, -lgsl -lgslcblas).
string(JOIN " " _nmrt_lcm ${LCM_LDFLAGS} ${JANSSON_LDFLAGS} ${GSL_LDFLAGS})
set(_nmrt_sanitize "")
if(NM_SANITIZE)
  set(_nmrt_sanitize "-fsanitize=address,undefined ")
endif()
set(_nmrt_libs "-lsundials_cvode -lsundials_arkode -lsundials_kinsol -lsundials_nvecserial -lsundials_sunlinsoldense -lsundials_sunmatrixdense -lsundials_sunlinsolklu -lsundials_sunmatrixsparse -lklu -lnlopt ${_nmrt_lcm} ${NM_DOUBLE_CONVERSION} -lsupc++ -pthread -ldl -lm")
file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/nmrt-link.txt CONTENT
  "${_nmrt_sanitize}-I${CMAKE_CURRENT_SOURCE_DIR}/include $<TARGET_FILE:nmrt> ${_nmrt_libs}\n")

# nmrt.pc for pkg-config (relocatable: the prefix is the file's place).
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/nmrt.pc.in ${CMAKE_CURRENT_BINARY_DIR}/nmrt.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/nmrt.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

# The same line for an installed libnmrt, written at install time so that
# `cmake --install --prefix P` gets P; `nmc build` looks in <prefix>/share/nm.
install(CODE "
  file(WRITE \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/share/nm/nmrt-link.txt\"
       \"${_nmrt_sanitize}-I\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_INCLUDEDIR} \${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_LIBDIR}/$<TARGET_FILE_NAME:nmrt> ${_nmrt_libs}\\n\")
  message(STATUS \"Installing: \$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/share/nm/nmrt-link.txt\")
")
