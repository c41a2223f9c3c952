# nm_add_model(<target> <model.nm>)
#
# Compiles a .nm model with nmc at build time (regenerated when the model,
# a file it may use (the standard library, the .nm files beside it) or the
# compiler changes) and links the generated C into the simulator
# executable <target>, placed in ${CMAKE_BINARY_DIR}/models/; the model's
# LCM type (<target>.lcm, for lcm-gen) is written beside the C. The generated C
# must compile warning-free, so it is built with -Wall -Wextra -Werror.
file(GLOB NM_COMPILER_SOURCES CONFIGURE_DEPENDS
     ${CMAKE_SOURCE_DIR}/compiler/nmc/*.py
     ${CMAKE_SOURCE_DIR}/compiler/nmc/templates/*.j2
     ${CMAKE_SOURCE_DIR}/dsl/nm.lark
     ${CMAKE_SOURCE_DIR}/dsl/std/*.nm)

function(nm_add_model target nm_file)
  get_filename_component(model ${nm_file} ABSOLUTE BASE_DIR ${CMAKE_CURRENT_SOURCE_DIR})
  set(c_file ${CMAKE_CURRENT_BINARY_DIR}/${target}.c)
  get_filename_component(model_dir ${model} DIRECTORY)
  file(GLOB neighbours CONFIGURE_DEPENDS ${model_dir}/*.nm)
  add_custom_command(
    OUTPUT ${c_file}
    BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/${target}.lcm
    COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${CMAKE_SOURCE_DIR}/compiler
            ${Python3_EXECUTABLE} -m nmc compile ${model} -o ${c_file}
    DEPENDS ${model} ${neighbours} ${NM_COMPILER_SOURCES}
    COMMENT "nmc compile ${nm_file}"
    VERBATIM)
  add_executable(${target} ${c_file})
  target_link_libraries(${target} PRIVATE nm::rt)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Werror)
  set_target_properties(${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/models)
endfunction()
