cmake_minimum_required(VERSION 3.16)
project(tsp_mds_planner_interfaces NONE)
enable_language(C CXX)

if(SKBUILD)
  # pip build (pyproject.toml): the ROS packages are the PyPI wheels installed into the prefix of
  # the interpreter that builds, and the install goes to that prefix too (the wheel's data).
  execute_process(
    COMMAND "${Python_EXECUTABLE}" -c "import sys; print(sys.prefix)"
    OUTPUT_VARIABLE _ros_prefix OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
  list(PREPEND CMAKE_PREFIX_PATH "${_ros_prefix}")
  # ament_index_get_resources (which finds the typesupports) reads the environment variable.
  set(ENV{AMENT_PREFIX_PATH} "${_ros_prefix}")
  set(Python3_EXECUTABLE "${Python_EXECUTABLE}")
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(nav_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RobotTour.msg"
  "srv/PlanTour.srv"
  "srv/PlanFleet.srv"
  "action/PlanTour.action"
  "action/PlanFleet.action"
  DEPENDENCIES action_msgs builtin_interfaces geometry_msgs nav_msgs
)

# The PyPI wheels' exported *__rosidl_generator_py targets carry the include directories of the
# machine that built them (/opt/python/...): keep the ones that exist here and add this
# interpreter's Python and NumPy headers. Targets of an apt install pass unchanged.
execute_process(
  COMMAND "${Python3_EXECUTABLE}" -c
    "import sysconfig, numpy; print(sysconfig.get_paths()['include'] + ';' + numpy.get_include())"
  OUTPUT_VARIABLE _py_includes OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  if(_target MATCHES "__rosidl_generator_py$")
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    set(_kept "")
    foreach(_dir IN LISTS _dirs)
      if(EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      endif()
    endforeach()
    list(APPEND _kept ${_py_includes})
    list(REMOVE_DUPLICATES _kept)
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
