# duet-inspect's contract, by running the binary: exit 0 on success, 1 when
# the description or the question is wrong (a typed error on stderr, nothing
# on stdout) or the IK did not converge, 2 on bad usage; fk and ik print one
# valid JSON object whose numbers are checked against closed forms and a
# round trip.
#   cmake -DINSPECT=path/to/duet-inspect -DROBOTS=examples/robots -DWORK=dir -P test_duet_inspect.cmake
cmake_minimum_required(VERSION 3.25)
foreach(var INSPECT ROBOTS WORK)
  if(NOT DEFINED ${var})
    message(FATAL_ERROR "test_duet_inspect.cmake needs -D${var}=…")
  endif()
endforeach()
file(MAKE_DIRECTORY ${WORK})
set(failures 0)

function(fail what)
  message(SEND_ERROR "FAILED: ${what}\n  command: duet-inspect ${ARGS}\n  exit: ${RC}\n  stdout: ${OUT}\n  stderr: ${ERR}")
  math(EXPR n "${failures} + 1")
  set(failures ${n} PARENT_SCOPE)
endfunction()

# Runs duet-inspect with ARGN; sets RC, OUT, ERR and ARGS in the caller.
macro(inspect)
  set(ARGS "${ARGN}")
  execute_process(COMMAND ${INSPECT} ${ARGN} RESULT_VARIABLE RC OUTPUT_VARIABLE OUT ERROR_VARIABLE ERR
                  TIMEOUT 60)
endmacro()

macro(expect_exit code)
  if(NOT RC STREQUAL "${code}")
    fail("exit status ${RC} (a crash or a timeout reads as text), expected ${code}")
  endif()
endmacro()

# An error: the exit status, a typed error naming `needle` on stderr, and
# no half-written output on stdout.
macro(expect_error code needle)
  expect_exit(${code})
  string(FIND "${ERR}" "${needle}" at)
  if(at EQUAL -1)
    fail("stderr does not say '${needle}'")
  endif()
  if(NOT OUT STREQUAL "")
    fail("stdout is not empty on an error")
  endif()
endmacro()

# check reports as it goes: an error ends the report (exit 1, the typed
# error on stderr) and never prints "ok".
macro(expect_check_error needle)
  expect_exit(1)
  string(FIND "${ERR}" "${needle}" at)
  if(at EQUAL -1)
    fail("stderr does not say '${needle}'")
  endif()
  if(OUT MATCHES "\nok\n")
    fail("check says ok on an error")
  endif()
endmacro()

# stdout is one JSON object: parsed by CMake's JSON reader, and nothing
# before or after it.
macro(expect_json)
  string(JSON type ERROR_VARIABLE json_error TYPE "${OUT}")
  string(STRIP "${OUT}" stripped)
  if(json_error OR NOT type STREQUAL "OBJECT" OR NOT stripped MATCHES "^{.*}$")
    fail("stdout is not one JSON object (${json_error})")
  endif()
endmacro()

# JSON number at `path...` of OUT within [low, high].
macro(expect_number low high)
  string(JSON value ERROR_VARIABLE json_error GET "${OUT}" ${ARGN})
  if(json_error OR NOT (value GREATER_EQUAL ${low} AND value LESS_EQUAL ${high}))
    fail("${ARGN} = '${value}', expected in [${low}, ${high}] ${json_error}")
  endif()
endmacro()

# A decimal as integer micrometres (CMake's math is integer-only);
# |x| < 1e-4 printed in e-notation reads as 0, within 0.1 mm.
function(micrometres value out)
  if(value MATCHES "[eE]" AND value GREATER -1e-4 AND value LESS 1e-4)
    set(${out} 0 PARENT_SCOPE)
    return()
  endif()
  if(NOT value MATCHES "^(-?)([0-9]+)(\\.([0-9]*))?$")
    message(SEND_ERROR "FAILED: '${value}' is not a plain decimal")
    set(${out} 0 PARENT_SCOPE)
    return()
  endif()
  set(sign "${CMAKE_MATCH_1}")
  set(whole "${CMAKE_MATCH_2}")
  set(fraction "${CMAKE_MATCH_4}000000")
  string(SUBSTRING "${fraction}" 0 6 fraction)
  math(EXPR um "${whole} * 1000000 + 1${fraction} - 1000000")
  if(sign)
    math(EXPR um "-${um}")
  endif()
  set(${out} ${um} PARENT_SCOPE)
endfunction()

# A two-joint robot with a closed-form tool position: the shoulder turns
# about z at 0.1 m, the elbow about y, the tool 0.3 m out along x.
set(two "${WORK}/two.urdf")
file(WRITE ${two} [=[<robot name="two">
  <link name="base"/>
  <link name="upper"/>
  <link name="lower"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" velocity="1.0" effort="10"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="upper"/>
    <child link="lower"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit velocity="2.0" effort="5"/>
  </joint>
</robot>
]=])

# --- usage -----------------------------------------------------------------
inspect()
expect_error(2 "usage")
inspect(frobnicate ${two})
expect_error(2 "usage")
inspect(ik ${two} base lower 1 2 3)
expect_error(2 "usage")

# --- check -----------------------------------------------------------------
inspect(check ${ROBOTS}/gen3.urdf)
expect_exit(0)
if(NOT OUT MATCHES "7 moving joints" OR NOT OUT MATCHES "\nok\n$")
  fail("check of gen3.urdf does not list a 7-joint chain and end with ok")
endif()
inspect(check ${ROBOTS}/dual_arm.urdf)
expect_exit(0)
inspect(check ${WORK}/does_not_exist.urdf)
expect_error(1 "file not found")

# A hostile file: 100 000 nested elements once crashed TinyXML (SIGSEGV).
string(REPEAT "<a>" 100000 opens)
string(REPEAT "</a>" 100000 closes)
file(WRITE ${WORK}/deep.urdf "<robot name=\"deep\"><link name=\"base\"/>${opens}${closes}</robot>\n")
inspect(check ${WORK}/deep.urdf)
expect_error(1 "nested too deeply")
string(FIND "${ERR}" "deep.urdf" at)
if(at EQUAL -1)
  fail("the error does not name the file")
endif()

# Not XML, and a mimic joint (refused, not treated as independent).
file(WRITE ${WORK}/broken.urdf "<robot name=\"x\"><link name=\"a\">")
inspect(check ${WORK}/broken.urdf)
expect_error(1 "not XML")
file(READ ${two} text)
string(REPLACE [=[<limit velocity="2.0" effort="5"/>]=]
               [=[<limit velocity="2.0" effort="5"/><mimic joint="shoulder"/>]=] text "${text}")
file(WRITE ${WORK}/mimic.urdf "${text}")
inspect(check ${WORK}/mimic.urdf)
expect_check_error("mimic")

# --- fk --------------------------------------------------------------------
inspect(fk ${two} base lower 0 0)
expect_exit(0)
expect_json()
string(JSON base GET "${OUT}" base)
string(JSON tip GET "${OUT}" tip)
if(NOT base STREQUAL "base" OR NOT tip STREQUAL "lower")
  fail("base/tip echoed as '${base}'/'${tip}'")
endif()
expect_number(0.3 0.3 position 0)
expect_number(0 0 position 1)
expect_number(0.1 0.1 position 2)
expect_number(1 1 quaternion_xyzw 3)
expect_number(1 1 matrix 3 3)

# Shoulder at pi/2: the tool swings to +y, the frame turns 90 degrees about z.
inspect(fk ${two} base lower 1.5707963267948966 0.4)
expect_exit(0)
expect_json()
expect_number(-1e-12 1e-12 position 0)
expect_number(0.299999999999 0.300000000001 position 1)
expect_number(0.099999999999 0.100000000001 position 2)
expect_number(-1e-12 1e-12 matrix 3 0)
expect_number(1 1 matrix 3 3)

inspect(fk ${two} base lower 0)
expect_error(1 "2 moving joints, got 1")
inspect(fk ${two} base lower 0 zero)
expect_error(1 "not a finite number")
inspect(fk ${two} base lower 0 nan)
expect_error(1 "not a finite number")
inspect(fk ${two} base hand 0 0)
expect_error(1 "unknown link")
inspect(fk ${WORK}/deep.urdf base a)
expect_error(1 "nested too deeply")

# --- ik: a round trip through fk on the Gen3 --------------------------------
set(gen3 ${ROBOTS}/gen3.urdf)
inspect(fk ${gen3} base_link end_effector_link 0.3 0.5 -0.2 1.2 0.1 0.6 -0.4)
expect_exit(0)
expect_json()
set(target "")
foreach(path "position 0" "position 1" "position 2" "quaternion_xyzw 0" "quaternion_xyzw 1"
             "quaternion_xyzw 2" "quaternion_xyzw 3")
  separate_arguments(path)
  string(JSON value GET "${OUT}" ${path})
  list(APPEND target ${value})
endforeach()
list(GET target 0 tx)
list(GET target 1 ty)
list(GET target 2 tz)

inspect(ik ${gen3} base_link end_effector_link ${target} --seed 0.2 0.4 -0.1 1.0 0.2 0.5 -0.3)
expect_exit(0)
expect_json()
string(JSON status GET "${OUT}" status)
if(NOT status STREQUAL "converged")
  fail("ik status '${status}' on a reachable target")
endif()
string(JSON n_q LENGTH "${OUT}" q)
if(NOT n_q EQUAL 7)
  fail("ik returned ${n_q} joint values")
endif()
set(q "")
foreach(i RANGE 6)
  string(JSON value GET "${OUT}" q ${i})
  list(APPEND q ${value})
endforeach()
# The solution, put back through fk, reaches the target (1 mm, loosely).
inspect(fk ${gen3} base_link end_effector_link ${q})
expect_exit(0)
expect_json()
foreach(axis 0 1 2)
  list(GET target ${axis} t)
  string(JSON value GET "${OUT}" position ${axis})
  micrometres(${t} t_um)
  micrometres(${value} v_um)
  math(EXPR off "${v_um} - ${t_um}")
  if(off GREATER 1000 OR off LESS -1000)
    fail("fk(ik(target)) is ${off} um off the target along axis ${axis}")
  endif()
endforeach()

# Unreachable (10 m away): still one JSON object, a status that says so, exit 1.
inspect(ik ${gen3} base_link end_effector_link 10 0 0 0 0 0 1)
expect_exit(1)
expect_json()
string(JSON status GET "${OUT}" status)
if(status STREQUAL "converged")
  fail("ik claims convergence 10 m away")
endif()
inspect(ik ${gen3} base_link end_effector_link 0.3 0 0.5 0 0 0 2)
expect_error(1 "not a unit quaternion")
inspect(ik ${gen3} base_link end_effector_link 0.3 0 0.5 0 0 0 1 --seed 0 0)
expect_error(1 "7 moving joints, got 2 seed values")

if(failures GREATER 0)
  message(FATAL_ERROR "${failures} duet-inspect check(s) failed")
endif()
message(STATUS "duet-inspect: every check passed")
