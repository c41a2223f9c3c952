# cmocka tests of libnmrt, labelled `runtime` (ctest -L runtime).
find_package(cmocka CONFIG REQUIRED)
if(NOT TARGET nm_cmocka)
  add_library(nm_cmocka INTERFACE)
  target_include_directories(nm_cmocka INTERFACE ${CMOCKA_INCLUDE_DIR})
  target_link_libraries(nm_cmocka INTERFACE ${CMOCKA_LIBRARIES})
endif()

# The hand-written model descriptors the tests share.
add_library(nm_test_models STATIC test_models.c)
target_link_libraries(nm_test_models PUBLIC nm::rt)
target_compile_options(nm_test_models PRIVATE -Wall -Wextra -Werror)

# nm_add_runtime_test(NAME SOURCE [WILL_FAIL])
#   One cmocka executable NAME from SOURCE, linked with libnmrt and the test
#   models, registered with ctest under label `runtime`. WILL_FAIL marks a
#   failing twin: the test passes only if the executable fails.
function(nm_add_runtime_test name source)
  cmake_parse_arguments(ARG "WILL_FAIL" "" "" ${ARGN})
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE nm_test_models nm::rt nm_cmocka)
  target_compile_options(${name} PRIVATE -Wall -Wextra -Werror)
  add_test(NAME runtime.${name} COMMAND ${name})
  set_tests_properties(runtime.${name} PROPERTIES LABELS runtime TIMEOUT 120)
  if(ARG_WILL_FAIL)
    set_tests_properties(runtime.${name} PROPERTIES WILL_FAIL TRUE)
  endif()
endfunction()

nm_add_runtime_test(test_solver test_solver.c)
nm_add_runtime_test(test_units test_units.c)
nm_add_runtime_test(test_params test_params.c)
nm_add_runtime_test(test_stimuli test_stimuli.c)
nm_add_runtime_test(test_csv test_csv.c)
nm_add_runtime_test(test_cli test_cli.c)
nm_add_runtime_test(test_harness_fails test_harness_fails.c WILL_FAIL)
nm_add_runtime_test(test_delays test_delays.c)
nm_add_runtime_test(test_stepper test_stepper.c)
nm_add_runtime_test(test_special test_special.c)
nm_add_runtime_test(test_powi test_powi.c)
# The LCM sink over memq:// and its event log. The test listens and sends
# with lcm-gen's publish/subscribe helpers, which the runtime's copy of the
# types leaves out (it loads liblcm only when a run streams): a copy of the
# types with them, its own object library (lcm-gen's C is not -Werror
# clean), linked before libnmrt, so that its definitions are the ones used.
set(nm_lcm_pubsub_dir ${CMAKE_CURRENT_BINARY_DIR}/lcm_pubsub)
file(GLOB nm_lcm_pubsub_types CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/runtime/lcm/*.lcm)
set(nm_lcm_pubsub_c "")
foreach(type ${nm_lcm_pubsub_types})
  get_filename_component(stem ${type} NAME_WE)
  list(APPEND nm_lcm_pubsub_c ${nm_lcm_pubsub_dir}/nm_${stem}.c)
endforeach()
add_custom_command(OUTPUT ${nm_lcm_pubsub_c}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${nm_lcm_pubsub_dir}
  COMMAND ${NM_LCM_GEN} -c --c-cpath ${nm_lcm_pubsub_dir} --c-hpath ${nm_lcm_pubsub_dir}
          ${nm_lcm_pubsub_types}
  DEPENDS ${nm_lcm_pubsub_types}
  COMMENT "lcm-gen: nm message types with publish/subscribe, for test_lcm")
add_library(nm_lcm_pubsub OBJECT ${nm_lcm_pubsub_c})
target_include_directories(nm_lcm_pubsub PUBLIC ${nm_lcm_pubsub_dir})
target_link_libraries(nm_lcm_pubsub PUBLIC PkgConfig::LCM)
nm_add_runtime_test(test_lcm test_lcm.c)
target_sources(test_lcm PRIVATE $<TARGET_OBJECTS:nm_lcm_pubsub>)
target_include_directories(test_lcm BEFORE PRIVATE ${nm_lcm_pubsub_dir})
target_link_libraries(test_lcm PRIVATE PkgConfig::LCM)
