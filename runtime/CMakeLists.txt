# libnmrt: the runtime every generated simulator links against.
include(GNUInstallDirs)

# LCM message types (lcm/*.lcm, package nm), generated at build time by
# lcm-gen: C for the runtime into build/lcm/c, Python for tools/nm-monitor and
# the tests into build/lcm/python. lcm-gen's C has warnings under -Wall
# -Wextra, so it is an object library of its own, without -Werror.
find_package(PkgConfig REQUIRED)
find_package(Threads REQUIRED)
pkg_check_modules(LCM REQUIRED IMPORTED_TARGET GLOBAL lcm)
# jansson (libjansson-dev) parses the --params JSON; GSL gives the
# regularised incomplete gamma functions (special.c). Both are linked from
# their archives (below); pkg-config checks that they are there.
pkg_check_modules(JANSSON REQUIRED jansson)
pkg_check_modules(GSL REQUIRED gsl)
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
  COMMAND ${NM_LCM_GEN} -c --c-no-pubsub --c-cpath ${nm_lcm_c_dir} --c-hpath ${nm_lcm_c_dir} ${nm_lcm_types}
  COMMAND ${NM_LCM_GEN} -p --ppath ${nm_lcm_py_dir} ${nm_lcm_types}
  DEPENDS ${nm_lcm_types}
  COMMENT "lcm-gen: nm message types (C and Python)")
add_library(nm_lcmtypes OBJECT ${nm_lcm_c})
target_include_directories(nm_lcmtypes PUBLIC $<BUILD_INTERFACE:${nm_lcm_c_dir}>)
# Headers only: liblcm is loaded when a run first streams (lcm_api.c), and
# the types' encoders and decoders need none of it (no pub/sub helpers).
target_include_directories(nm_lcmtypes PUBLIC ${LCM_INCLUDE_DIRS})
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
  src/cvode_nordsieck.c
  src/system.c
  src/delay.c
  src/analysis.c
  src/optimise.c
  src/nlopt_api.c
  src/lapack.c
  src/loader.c
  src/cli_analysis.c
  src/csv.c
  src/number_text.cc
  src/npy.c
  src/rows.c
  src/cli.c
  src/lcm_sink.c
  src/lcm_api.c
  src/lcm_cli.c
  $<TARGET_OBJECTS:nm_lcmtypes>
)
add_library(nm::rt ALIAS nmrt)
# CVODE's private state, with its libraries' own header (a system header:
# SUNDIALS' inline hash map is not written for -Wextra); no contraction to
# FMA, so that its sums round as CVODE's own (built without) do.
set_source_files_properties(src/cvode_nordsieck.c PROPERTIES
  COMPILE_OPTIONS "-isystem;${NM_CVODE_PRIVATE};-ffp-contract=off")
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
# LCM's and NLopt's headers only: their libraries are loaded on first use.
target_include_directories(nmrt PRIVATE ${LCM_INCLUDE_DIRS}
  $<TARGET_PROPERTY:NLopt::nlopt,INTERFACE_INCLUDE_DIRECTORIES>)
add_dependencies(nmrt nm_lcmtypes)
# LAPACKE is loaded at run time (lapack.c): linking it slows every start.
find_path(NM_LAPACKE_INCLUDE lapacke.h REQUIRED)
# double-conversion (libdouble-conversion-dev) writes the CSV numbers.
find_path(NM_DOUBLE_CONVERSION_INCLUDE double-conversion/double-to-string.h REQUIRED)
target_include_directories(nmrt PRIVATE ${NM_DOUBLE_CONVERSION_INCLUDE})
# Static archives: SUNDIALS from NM_SUNDIALS_PREFIX (built PIC, so that
# nmc build --shared libraries take it too), then those Debian ships PIC;
# resolving shared libraries' symbols was a quarter of an empty run's
# process (2.1 -> 1.5 ms with SUNDIALS static). In link order; libsupc++
# for double-conversion's function-local statics (its C++ needs no
# libstdc++), with gcc's unwinder static too (-static-libgcc: no libgcc_s
# to load). Shared: AMD, COLAMD, SuiteSparse_config, jansson and the GSL's
# CBLAS, whose archives are not PIC. NLopt and LCM (with glib), which have
# no archive, are loaded when a run first optimises or streams
# (nlopt_api.c, lcm_api.c), as LAPACKE is (lapack.c).
set(nm_sundials_names
  sundials_cvode sundials_arkode sundials_kinsol sundials_sunlinsolklu sundials_sunmatrixsparse
  sundials_nvecserial sundials_sunlinsoldense sundials_sunmatrixdense
  sundials_sunnonlinsolnewton sundials_sunnonlinsolfixedpoint sundials_generic)
set(nm_static_names klu btf gsl double-conversion)
set(nm_shared_names amd colamd suitesparseconfig jansson gslcblas)
# SUNDIALS' archives are installed with libnmrt (lib/nm/), so that an
# installed runtime does not need this tree's .deps: the target names them
# by their place in each (BUILD_INTERFACE, INSTALL_INTERFACE).
set(nm_sundials_archives "")
set(nm_sundials_link "")
set(nm_sundials_installed "")
set(nm_sundials_pc "")
foreach(name ${nm_sundials_names})
  find_library(NM_SUNDIALS_LIB_${name} NAMES lib${name}.a PATHS ${NM_SUNDIALS_PREFIX}/lib
               NO_DEFAULT_PATH REQUIRED)
  list(APPEND nm_sundials_archives ${NM_SUNDIALS_LIB_${name}})
  list(APPEND nm_sundials_link "$<BUILD_INTERFACE:${NM_SUNDIALS_LIB_${name}}>$<INSTALL_INTERFACE:$<INSTALL_PREFIX>/${CMAKE_INSTALL_LIBDIR}/nm/lib${name}.a>")
  list(APPEND nm_sundials_installed "\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_LIBDIR}/nm/lib${name}.a")
  list(APPEND nm_sundials_pc "\${libdir}/nm/lib${name}.a")
endforeach()
install(FILES ${nm_sundials_archives} DESTINATION ${CMAKE_INSTALL_LIBDIR}/nm)
set(nm_linked_libs "")
foreach(name ${nm_static_names})
  find_library(NM_LIB_${name} NAMES lib${name}.a REQUIRED)
  list(APPEND nm_linked_libs ${NM_LIB_${name}})
endforeach()
foreach(name ${nm_shared_names})
  find_library(NM_SO_${name} NAMES lib${name}.so REQUIRED)
  list(APPEND nm_linked_libs ${NM_SO_${name}})
endforeach()
# Its headers before /usr/include's (libsundials-dev's, of another build),
# for the runtime and its tests (nm.h itself includes none).
target_include_directories(nmrt BEFORE PUBLIC $<BUILD_INTERFACE:${NM_SUNDIALS_PREFIX}/include>)
# sunlinsol_klu.h includes klu.h, from SuiteSparse's own directory.
find_path(NM_KLU_INCLUDE klu.h PATH_SUFFIXES suitesparse REQUIRED)
target_include_directories(nmrt PRIVATE ${NM_KLU_INCLUDE})
target_link_libraries(nmrt PUBLIC
  ${nm_sundials_link}
  ${nm_linked_libs}
  supc++
  ${CMAKE_DL_LIBS}
  Threads::Threads
  m)
target_link_options(nmrt INTERFACE -static-libgcc)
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
# build of libnmrt from outside CMake (`nmc build` reads it): the same
# archives as the target's, then the shared libraries; the sanitizer flags
# must follow the library when it was built with them.
string(JOIN " " _nmrt_linked ${nm_linked_libs})
string(JOIN " " _nmrt_sundials ${nm_sundials_archives})
string(JOIN " " _nmrt_sundials_installed ${nm_sundials_installed})
string(JOIN " " _nmrt_sundials_pc ${nm_sundials_pc})
set(_nmrt_sanitize "")
if(NM_SANITIZE)
  set(_nmrt_sanitize "-fsanitize=address,undefined ")
endif()
set(_nmrt_libs "${_nmrt_linked} -lsupc++ -static-libgcc -pthread -ldl -lm")
file(GENERATE OUTPUT ${CMAKE_BINARY_DIR}/nmrt-link.txt CONTENT
  "${_nmrt_sanitize}-I${CMAKE_CURRENT_SOURCE_DIR}/include $<TARGET_FILE:nmrt> ${_nmrt_sundials} ${_nmrt_libs}\n")

# nmrt.pc for pkg-config (relocatable: the prefix is the file's place).
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/nmrt.pc.in ${CMAKE_CURRENT_BINARY_DIR}/nmrt.pc @ONLY)
install(FILES ${CMAKE_CURRENT_BINARY_DIR}/nmrt.pc DESTINATION ${CMAKE_INSTALL_LIBDIR}/pkgconfig)

# The same line for an installed libnmrt, written at install time so that
# `cmake --install --prefix P` gets P; `nmc build` looks in <prefix>/share/nm.
install(CODE "
  file(WRITE \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/share/nm/nmrt-link.txt\"
       \"${_nmrt_sanitize}-I\${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_INCLUDEDIR} \${CMAKE_INSTALL_PREFIX}/${CMAKE_INSTALL_LIBDIR}/$<TARGET_FILE_NAME:nmrt> ${_nmrt_sundials_installed} ${_nmrt_libs}\\n\")
  message(STATUS \"Installing: \$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/share/nm/nmrt-link.txt\")
")
