# Plots of one duet-teleop episode (gnuplot 5.4). Run by scripts/plot_run.sh:
#   gnuplot -e "episode='RUN/EP'; title='EP'; step=1; VL_l0=1.3; ...; VL_r6=1.3" scripts/plot_run.gp
# Reads EP/ticks.csv (columns by name) and EP/events.csv; writes into EP:
#   tracking_error.png  tool position error per arm [mm]
#   joint_velocity.png  |qd| / velocity limit per joint, both arms, with the 1.0 line
#   distances.png       smallest self-collision pair and arm-obstacle distances [mm]
#   haptic.png          haptic intensity per hand
#   fsm_timeline.png    dead-man FSM state per arm over time, injected faults marked
# VL_l0..VL_r6: the velocity limits [rad/s] (limits.csv); step: plot every step-th row.

if (!exists("episode")) { print "plot_run.gp: set episode='RUN/EPISODE' with -e"; exit status 2 }
if (!exists("title")) title = episode
if (!exists("step")) step = 1
ticks = episode . "/ticks.csv"
events = episode . "/events.csv"

set datafile separator ","
set terminal pngcairo size 1200,500 font ",10" noenhanced
set grid
set key outside right top
set xlabel "time [s]"
# A finite value or missing: "inf" (no pair / no obstacle in range) and "nan" are not drawn.
fin(x) = (x == x && abs(x) < 1e300) ? x : NaN

set output episode . "/tracking_error.png"
set title title . ": tracking error (tool position to the operator's target)"
set ylabel "error [mm]"
plot ticks every step using "t_s":(fin(column("track_err_l_m"))*1000) with lines lw 1.5 title "left", \
     ""    every step using "t_s":(fin(column("track_err_r_m"))*1000) with lines lw 1.5 title "right"

set output episode . "/joint_velocity.png"
set title title . ": commanded joint velocity / its limit (1.0 = at the limit)"
set ylabel "|qd| / limit"
set yrange [0:1.1]
plot for [j=0:6] ticks every step using "t_s":(abs(column(sprintf("qd_l%d", j)))/value(sprintf("VL_l%d", j))) \
         with lines lw 1 dt 1 title sprintf("left %d", j), \
     for [j=0:6] ticks every step using "t_s":(abs(column(sprintf("qd_r%d", j)))/value(sprintf("VL_r%d", j))) \
         with lines lw 1 dt 2 title sprintf("right %d", j), \
     1.0 with lines lw 2 lc rgb "red" title "limit"
set yrange [*:*]

set output episode . "/distances.png"
set title title . ": minimum distances"
set ylabel "distance [mm]"
set yrange [0:*]
plot ticks every step using "t_s":(fin(column("min_pair_m"))*1000) with lines lw 1.5 title "self-collision pair", \
     ""    every step using "t_s":(fin(column("min_obstacle_m"))*1000) with lines lw 1.5 title "arm-obstacle"
set yrange [*:*]

set output episode . "/haptic.png"
set title title . ": haptic intensity"
set ylabel "intensity"
set yrange [0:1.05]
plot ticks every step using "t_s":(fin(column("haptic_l"))) with lines lw 1.5 title "left", \
     ""    every step using "t_s":(fin(column("haptic_r"))) with lines lw 1.5 title "right"
set yrange [*:*]

set output episode . "/fsm_timeline.png"
set title title . ": dead-man FSM state per arm (faults: red bars)"
set ylabel ""
state(s) = s eq "ACTIVE" ? 2 : s eq "SAFE-STOP" ? 1 : s eq "IDLE" ? 0 : NaN
set ytics ("left IDLE" 0, "left SAFE-STOP" 1, "left ACTIVE" 2, "right IDLE" 4, "right SAFE-STOP" 5, "right ACTIVE" 6)
set yrange [-0.5:7]
plot ticks every step using "t_s":(state(strcol("state_l"))) with steps lw 2 title "left", \
     ""    every step using "t_s":(state(strcol("state_r")) + 4) with steps lw 2 title "right", \
     events using 1:(strcol(3) eq "fault" ? 7 : NaN) with impulses lw 2 lc rgb "red" title "fault start/end"
