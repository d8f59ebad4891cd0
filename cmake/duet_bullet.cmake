# Debian's Bullet in double precision (the "-float64" libraries): the
# simulator's link poses match duet's kinematics to 1e-6 m only in double.
# Every target that includes a Bullet header must see BT_USE_DOUBLE_PRECISION,
# or its btScalar disagrees with the library's: link duet::bullet, never the
# plain libraries.
if(TARGET duet::bullet)
  return()
endif()
find_path(DUET_BULLET_INCLUDE_DIR btBulletDynamicsCommon.h PATH_SUFFIXES bullet)
find_library(DUET_BULLET_DYNAMICS BulletDynamics-float64)
find_library(DUET_BULLET_COLLISION BulletCollision-float64)
find_library(DUET_BULLET_LINEAR_MATH LinearMath-float64)
if(DUET_BULLET_INCLUDE_DIR AND DUET_BULLET_DYNAMICS AND DUET_BULLET_COLLISION AND DUET_BULLET_LINEAR_MATH)
  add_library(duet_bullet INTERFACE)
  add_library(duet::bullet ALIAS duet_bullet)
  target_include_directories(duet_bullet SYSTEM INTERFACE "${DUET_BULLET_INCLUDE_DIR}")
  target_compile_definitions(duet_bullet INTERFACE BT_USE_DOUBLE_PRECISION)
  target_link_libraries(duet_bullet INTERFACE "${DUET_BULLET_DYNAMICS}" "${DUET_BULLET_COLLISION}"
                                              "${DUET_BULLET_LINEAR_MATH}")
  set(DUET_HAVE_BULLET ON)
else()
  message(STATUS "duet: Bullet (libbullet-dev, double precision) not found: no simulator, no duet-teleop")
  set(DUET_HAVE_BULLET OFF)
endif()
