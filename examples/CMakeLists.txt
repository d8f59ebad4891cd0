add_executable(01_forward_kinematics 01_forward_kinematics.cpp)
target_link_libraries(01_forward_kinematics PRIVATE duet::duet)

add_executable(duet-inspect duet_inspect.cpp)
target_link_libraries(duet-inspect PRIVATE duet::duet)

add_executable(02_dual_arm_controller 02_dual_arm_controller.cpp)
target_link_libraries(02_dual_arm_controller PRIVATE duet::duet)

# The main job: the teleop app on the Bullet simulator (examples/sim,
# examples/teleop). CLI11 and nlohmann/json from Debian.
if(DUET_HAVE_BULLET)
  find_package(CLI11 REQUIRED)
  find_package(nlohmann_json 3 REQUIRED)
  add_executable(duet-teleop teleop/duet_teleop.cpp)
  target_include_directories(duet-teleop PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
  target_link_libraries(duet-teleop PRIVATE duet::duet duet::bullet CLI11::CLI11 nlohmann_json::nlohmann_json)
  target_compile_definitions(duet-teleop PRIVATE
    DUET_TELEOP_DEFAULT_CONFIG="${CMAKE_CURRENT_SOURCE_DIR}/config/dual_arm_gen3.json"
    DUET_TELEOP_PLOT_SCRIPT="${PROJECT_SOURCE_DIR}/scripts/plot_run.sh")
endif()
