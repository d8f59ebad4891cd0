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
  # The clouds' wire codec (--cloud reports each fused cloud's size on the wire): libzstd.
  find_package(zstd REQUIRED)
  target_link_libraries(duet-teleop PRIVATE zstd::libzstd_shared)
  target_compile_definitions(duet-teleop PRIVATE
    DUET_TELEOP_DEFAULT_CONFIG="${CMAKE_CURRENT_SOURCE_DIR}/config/dual_arm_gen3.json"
    DUET_TELEOP_DEFAULT_PERCEPTION_CONFIG="${CMAKE_CURRENT_SOURCE_DIR}/config/perception.json"
    DUET_TELEOP_PLOT_SCRIPT="${PROJECT_SOURCE_DIR}/scripts/plot_run.sh")
endif()

# The reference system's middleware (ZeroC Ice 3.7 and IceStorm, Debian's
# libzeroc-ice-dev and zeroc-ice-compilers): duet-teleop's --source ice,
# --driver ice and sim-ice, and --serve-arms (examples/ice/README.md). Ice
# ships no CMake package: slice2cpp, the headers and the C++11 libraries are
# found one by one.
if(TARGET duet-teleop)
  find_program(DUET_SLICE2CPP slice2cpp)
  find_path(DUET_ICE_INCLUDE_DIR Ice/Ice.h)
  find_library(DUET_ICE_LIBRARY Ice++11)
  find_library(DUET_ICESTORM_LIBRARY IceStorm++11)
  if(DUET_SLICE2CPP AND DUET_ICE_INCLUDE_DIR AND DUET_ICE_LIBRARY AND DUET_ICESTORM_LIBRARY)
    find_package(Threads REQUIRED)
    set(slice_dir ${CMAKE_CURRENT_SOURCE_DIR}/ice/slice)
    set(generated_dir ${CMAKE_CURRENT_BINARY_DIR}/ice_generated)
    set(generated_sources)
    foreach(name VRControllerPub KinovaArm)
      add_custom_command(OUTPUT ${generated_dir}/${name}.cpp ${generated_dir}/${name}.h
                         COMMAND ${CMAKE_COMMAND} -E make_directory ${generated_dir}
                         COMMAND ${DUET_SLICE2CPP} --output-dir ${generated_dir} ${slice_dir}/${name}.ice
                         DEPENDS ${slice_dir}/${name}.ice VERBATIM)
      list(APPEND generated_sources ${generated_dir}/${name}.cpp)
    endforeach()
    add_library(duet_ice STATIC ${generated_sources} ice/ice_link.cpp)
    target_include_directories(duet_ice PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} PRIVATE ${generated_dir})
    target_include_directories(duet_ice SYSTEM PRIVATE ${DUET_ICE_INCLUDE_DIR})
    target_compile_definitions(duet_ice PUBLIC DUET_WITH_ICE=1 PRIVATE ICE_CPP11_MAPPING)
    target_link_libraries(duet_ice PUBLIC duet::duet nlohmann_json::nlohmann_json Threads::Threads
                                   PRIVATE ${DUET_ICESTORM_LIBRARY} ${DUET_ICE_LIBRARY})
    target_link_libraries(duet-teleop PRIVATE duet_ice)
    target_compile_definitions(duet-teleop PRIVATE
      DUET_TELEOP_DEFAULT_ROBOCOMP_CONFIG="${CMAKE_CURRENT_SOURCE_DIR}/config/robocomp.json")
  else()
    message(WARNING "ZeroC Ice not found (slice2cpp, Ice/Ice.h, libIce++11, libIceStorm++11): duet-teleop is built "
                    "without the reference system's middleware (scripts/install-deps.sh installs it)")
  endif()
endif()

# The real Gen3 over Kinova's Kortex C++ API (examples/kinova/README.md): only
# with -DDUET_WITH_KORTEX=ON and the unpacked SDK at KORTEX_ROOT. Its logic
# (examples/kinova/kortex_logic.hpp) is tested without the SDK (test_drivers).
if(DUET_WITH_KORTEX)
  set(KORTEX_ROOT "/opt/kortex" CACHE PATH "The unpacked Kortex C++ API: include/ and lib/release/libKortexApiCpp.a")
  find_path(KORTEX_INCLUDE_DIR BaseCyclicClientRpc.h PATHS "${KORTEX_ROOT}/include/client_stubs" NO_DEFAULT_PATH NO_CACHE)
  find_library(KORTEX_LIBRARY NAMES KortexApiCpp PATHS "${KORTEX_ROOT}/lib/release" NO_DEFAULT_PATH NO_CACHE)
  if(NOT KORTEX_INCLUDE_DIR OR NOT KORTEX_LIBRARY)
    message(FATAL_ERROR "DUET_WITH_KORTEX: no Kortex C++ API under KORTEX_ROOT=${KORTEX_ROOT} (expected "
                        "include/client_stubs/BaseCyclicClientRpc.h and lib/release/libKortexApiCpp.a; "
                        "see examples/kinova/README.md)")
  endif()
  find_package(Threads REQUIRED)
  add_library(duet_kortex_sdk STATIC IMPORTED)
  set_target_properties(duet_kortex_sdk PROPERTIES IMPORTED_LOCATION "${KORTEX_LIBRARY}")
  # SYSTEM: the SDK's (and its bundled protobuf's) warnings are not ours.
  target_include_directories(duet_kortex_sdk SYSTEM INTERFACE
    "${KORTEX_ROOT}/include" "${KORTEX_ROOT}/include/client" "${KORTEX_ROOT}/include/common"
    "${KORTEX_ROOT}/include/messages" "${KORTEX_ROOT}/include/client_stubs" "${KORTEX_ROOT}/include/google")
  target_compile_definitions(duet_kortex_sdk INTERFACE _OS_UNIX)
  target_link_libraries(duet_kortex_sdk INTERFACE Threads::Threads)
  # The driver is a header: this library compiles it against the SDK.
  file(CONFIGURE OUTPUT "${CMAKE_CURRENT_BINARY_DIR}/kortex_driver.cpp"
       CONTENT "#include \"kinova/kortex_driver.hpp\"\n")
  add_library(duet_kortex STATIC "${CMAKE_CURRENT_BINARY_DIR}/kortex_driver.cpp")
  target_include_directories(duet_kortex PUBLIC "${CMAKE_CURRENT_SOURCE_DIR}")
  target_link_libraries(duet_kortex PUBLIC duet::duet duet_kortex_sdk)
endif()
