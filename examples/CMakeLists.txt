add_executable(01_forward_kinematics 01_forward_kinematics.cpp)
target_link_libraries(01_forward_kinematics PRIVATE duet::duet)

add_executable(duet-inspect duet_inspect.cpp)
target_link_libraries(duet-inspect PRIVATE duet::duet)

add_executable(02_dual_arm_controller 02_dual_arm_controller.cpp)
target_link_libraries(02_dual_arm_controller PRIVATE duet::duet)
