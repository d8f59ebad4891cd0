# Whole episodes of duet-teleop, judged from the run folder alone by
# duet-check-run (written apart from the controller: limits from the lab's URDF and
# config, checked by finite differences; collisions; a controlled stop after every fault) and by each
# episode's result.json (the scene's own success test).
#   cmake -DAPP=duet-teleop -DCHECK=duet-check-run -DWORK=dir -DMODE=tasks|adversarial|faults|kinematic|cloud -P test_teleop_run.cmake
cmake_minimum_required(VERSION 3.25)
foreach(var APP CHECK WORK MODE)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "test_teleop_run.cmake needs -D${var}=…")
  endif()
endforeach()
file(REMOVE_RECURSE ${WORK})
set(failures 0)

# Runs the app into WORK/<name> with ARGN, then the checker on it.
function(run_and_check name)
  set(folder ${WORK}/${name})
  execute_process(COMMAND ${APP} --quiet --no-plots --out ${folder} ${ARGN}
                  RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err TIMEOUT 900)
  message(STATUS "duet-teleop ${ARGN}:\n${out}")
  if(NOT rc STREQUAL "0")
    message(SEND_ERROR "FAILED: duet-teleop ${ARGN} exited ${rc}\n${err}")
    return()
  endif()
  execute_process(COMMAND ${CHECK} ${folder} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err TIMEOUT 300)
  if(NOT rc STREQUAL "0")
    message(SEND_ERROR "FAILED: duet-check-run ${folder} exited ${rc}\n${out}\n${err}")
  else()
    message(STATUS "duet-check-run ${folder}: ${out}")
  endif()
endfunction()

# Every result.json under WORK/<name>: `key` must read `want`.
function(expect_results name key want)
  file(GLOB results ${WORK}/${name}/*/result.json)
  if(NOT results)
    message(SEND_ERROR "FAILED: no result.json under ${WORK}/${name}")
  endif()
  foreach(file ${results})
    file(READ ${file} json)
    string(JSON value GET "${json}" ${key})
    if(NOT value STREQUAL "${want}")
      message(SEND_ERROR "FAILED: ${file}: ${key} is ${value}, expected ${want}")
    endif()
  endforeach()
endfunction()

if(MODE STREQUAL "tasks")
  # Each of the six tasks succeeds with the scripted operator (seed 1),
  # with no collision of an arm link.
  run_and_check(tasks --seed 1)
  expect_results(tasks success ON)
  expect_results(tasks self_collisions 0)
  expect_results(tasks env_collisions 0)
elseif(MODE STREQUAL "adversarial")
  # The adversarial operator steers the hands into each other, the torso and
  # the table, through singularities and out of reach: no collision, no
  # limit broken.
  run_and_check(adversarial --source adversarial --task cubes --seed 3 --reps 2)
  expect_results(adversarial self_collisions 0)
  expect_results(adversarial env_collisions 0)
elseif(MODE STREQUAL "faults")
  # Each fault, injected mid-motion (the left hand carries the pencil at
  # 9–12 s): a controlled stop inside the limits, checked by the checker.
  # Dead-man chatter at 20 Hz stops the arm: the configured engage_hold
  # (100 ms) is longer than any squeeze of the chatter.
  foreach(fault heartbeat_loss@10+0.4 nan_pose@10+0.2 pose_jump@10+0.2 dead_man_chatter@10+0.5 link_loss@10)
    string(REGEX REPLACE "[@+.]" "_" name "${fault}")
    run_and_check(${name} --task pencil --seed 5 --fault ${fault} --duration 13)
    expect_results(${name} self_collisions 0)
    expect_results(${name} env_collisions 0)
  endforeach()
elseif(MODE STREQUAL "kinematic")
  # The same app on the emulated Gen3 (--driver kinematic): every task's
  # script runs through the controller, a heartbeat loss mid-motion ends in
  # a controlled stop, the limits hold; the task is not judged.
  run_and_check(kinematic --driver kinematic --seed 2 --fault heartbeat_loss@6+0.4)
  expect_results(kinematic "extra;judged" OFF)
  expect_results(kinematic success OFF)
elseif(MODE STREQUAL "cloud")
  # --cloud: the rig's sensors in the episode's world, the fused clouds in
  # the episode's folder. Every fused cloud has both arms' states at its
  # capture time (the arms' history holds it: exact or interpolated, never
  # too old, too new or a gap), coloured clouds have painted points and
  # their PLY files, and both views are drawn. The pipeline's parts have
  # their oracles in test_perception, test_sim_sensors and test_cloud_codec.
  run_and_check(cloud --task handover --seed 1 --duration 3 --cloud)
  file(GLOB folders LIST_DIRECTORIES true ${WORK}/cloud/handover-*)
  if(NOT folders)
    message(SEND_ERROR "FAILED: no episode folder under ${WORK}/cloud")
  endif()
  foreach(folder ${folders})
    foreach(view cloud-above.png cloud-side.png clouds.csv)
      if(NOT EXISTS ${folder}/${view})
        message(SEND_ERROR "FAILED: ${folder}/${view} was not written")
      endif()
    endforeach()
    file(STRINGS ${folder}/clouds.csv rows)
    list(POP_FRONT rows header)
    list(LENGTH rows fused)
    # 3 s of 10 Hz scans, each fused 150 ms after its capture.
    if(fused LESS 25)
      message(SEND_ERROR "FAILED: ${folder}: ${fused} clouds fused in 3 s, expected at least 25")
    endif()
    set(coloured 0)
    foreach(row ${rows})
      string(REPLACE "," ";" cells "${row}")
      list(GET cells 4 painted)
      list(GET cells 7 image_skew)
      list(GET cells 9 left)
      list(GET cells 10 right)
      list(LENGTH cells n)
      if(NOT left MATCHES "^(exact|interpolated)$" OR NOT right MATCHES "^(exact|interpolated)$")
        message(SEND_ERROR "FAILED: ${folder}: a cloud without the arms at its capture time: ${row}")
      endif()
      if(NOT image_skew STREQUAL "nan")
        math(EXPR coloured "${coloured} + 1")
        if(painted LESS 1000)
          message(SEND_ERROR "FAILED: ${folder}: a coloured cloud with ${painted} painted points: ${row}")
        endif()
      endif()
      if(n EQUAL 13)
        list(GET cells 12 ply)
        if(NOT EXISTS ${folder}/${ply})
          message(SEND_ERROR "FAILED: ${folder}: ${ply} named in clouds.csv does not exist")
        endif()
      endif()
    endforeach()
    if(coloured LESS 10)
      message(SEND_ERROR "FAILED: ${folder}: ${coloured} coloured clouds in 3 s, expected at least 10 (5 Hz images)")
    endif()
    file(GLOB plys ${folder}/clouds/*.ply)
    list(LENGTH plys written)
    if(written LESS 5)
      message(SEND_ERROR "FAILED: ${folder}: ${written} PLY files, expected at least 5 (two a second)")
    endif()
  endforeach()
else()
  message(FATAL_ERROR "MODE ${MODE}: tasks, adversarial, faults, kinematic or cloud")
endif()
