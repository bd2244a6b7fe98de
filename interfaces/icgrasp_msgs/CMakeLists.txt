cmake_minimum_required(VERSION 3.8)
project(icgrasp_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Grasp.msg"
  "srv/PlanGrasps.srv"
  DEPENDENCIES geometry_msgs sensor_msgs std_msgs
)

# The ROS 2 PyPI wheels export their <pkg>__rosidl_generator_py targets with the include
# folders of the machine that built the wheels (/opt/python/...), which CMake refuses when
# they do not exist: point those targets at this interpreter's Python and NumPy headers
# (Python3_INCLUDE_DIRS, Python3_NumPy_INCLUDE_DIRS, set by rosidl_generator_py). On a full
# ROS install no target matches and nothing changes.
get_directory_property(_imported_targets IMPORTED_TARGETS)
foreach(_t IN LISTS _imported_targets)
  get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
  if(_dirs)
    set(_new_dirs)
    set(_changed FALSE)
    foreach(_d IN LISTS _dirs)
      if(_d MATCHES "^/opt/python/")
        set(_changed TRUE)
      elseif(NOT _d STREQUAL "")
        list(APPEND _new_dirs "${_d}")
      endif()
    endforeach()
    if(_changed)
      list(APPEND _new_dirs ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
      list(REMOVE_DUPLICATES _new_dirs)
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new_dirs}")
    endif()
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
