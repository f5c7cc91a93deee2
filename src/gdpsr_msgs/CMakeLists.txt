cmake_minimum_required(VERSION 3.8)
project(gdpsr_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Action.msg"
  "msg/Observation.msg"
  "msg/FilterState.msg"
  "msg/PolicySnapshot.msg"
  "msg/LearningStatus.msg"
  "msg/EnvStatus.msg"
  "msg/EvaluationResult.msg"
  "srv/DescribeEnv.srv"
  "srv/Reset.srv"
  "srv/SaveModel.srv"
  "srv/LoadModel.srv"
  "action/Learn.action"
  "action/Evaluate.action"
  DEPENDENCIES std_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
