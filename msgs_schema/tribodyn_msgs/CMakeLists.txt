cmake_minimum_required(VERSION 3.16)
project(tribodyn_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

set(msg_files
  "msg/EngagementRequest.msg"
  "msg/EngagementReply.msg"
  "msg/EhlDiagnostics.msg"
  "msg/EhlDiscretization.msg"
  "msg/EhlSnapshot.msg"
  "msg/SolutionSummary.msg"
  "msg/SensorBlock.msg"
  "msg/DynamicTransmissionError.msg"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES std_msgs builtin_interfaces
)

# Pitfall of the PyPI ROS wheels (../shared/ROS.md): the exported *__rosidl_generator_py targets
# of the message wheels hard-code include dirs /opt/python/cp311-cp311/... from the wheels' build
# machine. Rewrite them to this interpreter's Python and NumPy include dirs.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
set(_tribodyn_fixed_targets "")
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_tgt ${_imported})
  get_target_property(_inc ${_tgt} INTERFACE_INCLUDE_DIRECTORIES)
  if(_inc AND "${_inc}" MATCHES "/opt/python/")
    set(_new "")
    foreach(_d ${_inc})
      if("${_d}" MATCHES "/opt/python/")
        if("${_d}" MATCHES "numpy")
          list(APPEND _new ${Python3_NumPy_INCLUDE_DIRS})
        else()
          list(APPEND _new ${Python3_INCLUDE_DIRS})
        endif()
      else()
        list(APPEND _new "${_d}")
      endif()
    endforeach()
    list(REMOVE_DUPLICATES _new)
    set_target_properties(${_tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new}")
    list(APPEND _tribodyn_fixed_targets ${_tgt})
  endif()
endforeach()
message(STATUS "tribodyn_msgs: rewrote /opt/python include dirs of: ${_tribodyn_fixed_targets}")

ament_export_dependencies(rosidl_default_runtime)
ament_package()
