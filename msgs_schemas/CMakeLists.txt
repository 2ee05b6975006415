cmake_minimum_required(VERSION 3.8)
project(contact_planning_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

set(interface_deps builtin_interfaces service_msgs)
foreach(dep ${interface_deps})
  find_package(${dep} REQUIRED)
endforeach()

# Workaround for the ROS 2 Jazzy PyPI wheels (see DESIGN.md): their exported
# <dep>::<dep>__rosidl_generator_py targets list include directories of the machine that
# built the wheels (/opt/python/cp311-cp311/...), which do not exist here, and CMake's
# generate step fails. Where (and only where) a listed directory is missing, replace the
# property by this machine's Python and NumPy include directories. On a normal ROS install
# every listed directory exists and nothing is changed.
foreach(dep ${interface_deps})
  set(_target "${dep}::${dep}__rosidl_generator_py")
  if(TARGET ${_target})
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    set(_broken FALSE)
    if(_dirs)
      foreach(_dir ${_dirs})
        if(NOT _dir MATCHES "^\\$<" AND NOT EXISTS "${_dir}")
          set(_broken TRUE)
        endif()
      endforeach()
    endif()
    if(_broken)
      find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
      message(STATUS "contact_planning_interfaces: ${_target} lists missing include "
        "directories (${_dirs}); using ${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
      set_property(TARGET ${_target} PROPERTY
        INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
    endif()
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "srv/SolvePosture.srv"
  "srv/PlanContacts.srv"
  "srv/CancelPlan.srv"
  "srv/GeneratorHealth.srv"
  "srv/PlanMotion.srv"
  DEPENDENCIES ${interface_deps}
)

# JSON Schemas of the JSON payloads carried by the services' string fields.
install(DIRECTORY schemas/
  DESTINATION share/${PROJECT_NAME}/schemas
  FILES_MATCHING PATTERN "*.schema.json"
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
