cmake_minimum_required(VERSION 3.20)
# nm's one version is the compiler's (compiler/nmc/__init__.py), which
# pyproject.toml reads too: the runtime, its CMake package and nmrt.pc carry it.
file(STRINGS ${CMAKE_CURRENT_SOURCE_DIR}/compiler/nmc/__init__.py nm_version_line
     REGEX "^__version__ = \"[0-9]+\\.[0-9]+\\.[0-9]+\"")
string(REGEX MATCH "[0-9]+\\.[0-9]+\\.[0-9]+" nm_version "${nm_version_line}")
if(NOT nm_version)
  message(FATAL_ERROR "no __version__ = \"X.Y.Z\" in compiler/nmc/__init__.py")
endif()
# C++ only for runtime/src/number_text.cc, the shim over double-conversion.
project(nm VERSION ${nm_version} LANGUAGES C CXX)

# nm: the runtime library (libnmrt), its cmocka tests, the models under
# models/ (compiled by nmc at build time) and the Python test suites, all
# driven by ctest.

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
set(CMAKE_CXX_STANDARD 11)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE RelWithDebInfo)
endif()

option(NM_SANITIZE "Build with AddressSanitizer and UBSan (runtime tests and a few generated models)" OFF)
option(NM_BUILD_MODELS "Compile the models under models/ and run the Python suites" ON)
if(NM_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=address,undefined)
endif()

# SUNDIALS as tools/build_sundials.sh builds it (tools/setup.sh runs it):
# Debian's own source at -O3, static; Debian's binaries are unoptimised.
set(NM_SUNDIALS_PREFIX ${CMAKE_SOURCE_DIR}/.deps/sundials CACHE PATH
    "SUNDIALS 6.4 install with static, position-independent libraries")
find_package(SUNDIALS 6.4 CONFIG PATHS ${NM_SUNDIALS_PREFIX} NO_DEFAULT_PATH)
if(NOT SUNDIALS_FOUND)
  message(FATAL_ERROR "no SUNDIALS 6.4 in ${NM_SUNDIALS_PREFIX}: run tools/setup.sh "
                      "(or tools/build_sundials.sh), or set NM_SUNDIALS_PREFIX")
endif()
# CVODE's private header, which tools/build_sundials.sh installs beside the
# libraries it built from the same source (runtime/src/cvode_nordsieck.c).
set(NM_CVODE_PRIVATE ${NM_SUNDIALS_PREFIX}/include/nm-private)
if(NOT EXISTS ${NM_CVODE_PRIVATE}/cvode_impl.h)
  message(FATAL_ERROR "no ${NM_CVODE_PRIVATE}/cvode_impl.h: run tools/setup.sh "
                      "(or tools/build_sundials.sh ${NM_SUNDIALS_PREFIX})")
endif()
find_package(NLopt REQUIRED)
find_package(Python3 REQUIRED COMPONENTS Interpreter)

enable_testing()
add_subdirectory(runtime)
add_subdirectory(tests/runtime)
if(NM_BUILD_MODELS)
  include(cmake/nm_add_model.cmake)
  add_subdirectory(models)
  add_subdirectory(tests)
endif()
if(NM_SANITIZE)
  # Generated simulators linked against this sanitized libnmrt, run through
  # simulation, analysis and a threaded optimisation.
  add_test(NAME sanitized_models COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider
           ${CMAKE_SOURCE_DIR}/tests/sanitized)
  set_tests_properties(sanitized_models PROPERTIES LABELS runtime TIMEOUT 600 ENVIRONMENT
    "NM_BUILD_DIR=${CMAKE_BINARY_DIR};PYTHONPATH=${CMAKE_SOURCE_DIR}/compiler;PYTHONDONTWRITEBYTECODE=1")
endif()
