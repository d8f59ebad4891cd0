#!/usr/bin/python3
"""duet against the reference system's middleware, over loopback only.

Starts its own IceBox with IceStorm on 127.0.0.1 (and stops it), the fake
VR front-end (examples/ice/fake_frontend.py) playing a replay that
duet-teleop recorded from its scripted operator, and duet-teleop subscribed
to the front-end's topic. Judged from the run folder (RUN_FOLDER.md), the
front-end's haptics log and the served arms' answers — never from duet's
own code:

  follow     --driver sim-ice: the arms follow, haptics come back on the
             topic, and killing the publisher ends in SAFE-STOP within the
             heartbeat timeout plus one tick of its last message; the run
             passes duet-check-run.
  malformed  --serve-arms in one process, --driver ice in another, the
             operator holding still: a NaN, a non-unit quaternion and a
             position 100 m away each stop both arms at the tick they
             arrive, and are logged.
  served     --serve-arms and a KinovaArm client: the arm moves at the
             commanded speed; a wrong-length, NaN or too-fast command stops
             it (it does not move on), and is logged.

    test_ice_loopback.py MODE --app duet-teleop --check duet-check-run
                         --frontend fake_frontend.py --slice DIR --work DIR
"""

import argparse
import csv
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

PERIOD_S = 0.001
HEARTBEAT_TIMEOUT_S = 0.100  # examples/config/dual_arm_gen3.json, fsm.heartbeat_timeout_ms
failures = []


def check(ok, what):
    print(("ok:     " if ok else "FAILED: ") + what, flush=True)
    if not ok:
        failures.append(what)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port, timeout_s):
    until = time.monotonic() + timeout_s
    while time.monotonic() < until:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.05)
    return False


class World:
    """IceBox with IceStorm, ports of its own, the processes it started."""

    def __init__(self, args):
        self.args, self.procs = args, []
        self.work = args.work
        shutil.rmtree(self.work, ignore_errors=True)
        os.makedirs(os.path.join(self.work, "db"))
        self.storm_port, self.left_port, self.right_port = free_port(), free_port(), free_port()
        with open(os.path.join(self.work, "icestorm.cfg"), "w") as f:
            f.write("IceStorm.InstanceName=IceStorm\n"
                    f"IceStorm.TopicManager.Endpoints=tcp -h 127.0.0.1 -p {self.storm_port}\n"
                    "IceStorm.Publish.Endpoints=tcp -h 127.0.0.1\n"
                    f"IceStorm.LMDB.Path={os.path.join(self.work, 'db')}\nIceStorm.LMDB.MapSize=16\n")
        with open(os.path.join(self.work, "icebox.cfg"), "w") as f:
            f.write("IceBox.Service.IceStorm=IceStormService,37:createIceStorm "
                    f"--Ice.Config={os.path.join(self.work, 'icestorm.cfg')}\n")
        self.robocomp = os.path.join(self.work, "robocomp.json")
        with open(self.robocomp, "w") as f:
            json.dump({"robocomp": {
                "topic_manager": f"IceStorm/TopicManager:tcp -h 127.0.0.1 -p {self.storm_port}",
                "left_arm_endpoints": f"tcp -h 127.0.0.1 -p {self.left_port}",
                "right_arm_endpoints": f"tcp -h 127.0.0.1 -p {self.right_port}",
                "left_arm_proxy": f"kinovaarm:tcp -h 127.0.0.1 -p {self.left_port}",
                "right_arm_proxy": f"kinovaarm:tcp -h 127.0.0.1 -p {self.right_port}",
                # CI shares two cores among parallel tests: a call late by more
                # than the default 20 ms is likely there, and not what is tested.
                "call_timeout_ms": 250, "retry_after_ms": 250, "command_stale_ms": 100}}, f)
        print(f"ports: IceStorm {self.storm_port}, arms {self.left_port} {self.right_port}", flush=True)

    def start(self, name, command):
        log = open(os.path.join(self.work, name + ".log"), "w")
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
        self.procs.append((name, proc))
        return proc

    def icestorm(self):
        self.start("icebox", ["icebox", "--Ice.Config=" + os.path.join(self.work, "icebox.cfg")])
        if not wait_port(self.storm_port, 20):
            sys.exit("IceStorm did not start: " + self.log("icebox"))

    def log(self, name):
        with open(os.path.join(self.work, name + ".log")) as f:
            return f.read()

    def stop_all(self):
        for _, proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()


def ice_modules(slice_dir):
    import Ice
    Ice.loadSlice("-I" + Ice.getSliceDir() + " " + os.path.join(Ice.getSliceDir(), "IceStorm", "IceStorm.ice"))
    Ice.loadSlice(os.path.join(slice_dir, "KinovaArm.ice"))
    import IceStorm
    import RoboCompKinovaArm
    return Ice, IceStorm, RoboCompKinovaArm


def wait_subscribed(world, timeout_s):
    """Until duet-teleop's subscriber is on the topic (so no sample is lost)."""
    Ice, IceStorm, _ = ice_modules(world.args.slice)
    with Ice.initialize() as ic:
        manager = IceStorm.TopicManagerPrx.checkedCast(
            ic.stringToProxy(f"IceStorm/TopicManager:tcp -h 127.0.0.1 -p {world.storm_port}"))
        until = time.monotonic() + timeout_s
        while time.monotonic() < until:
            try:
                if manager.retrieve("VRControllerPub").getSubscribers():
                    return True
            except IceStorm.NoSuchTopic:
                pass
            time.sleep(0.05)
    return False


def record_replay(world):
    """The scripted operator's stream of the pencil task (10 s), as a replay file."""
    prefix = os.path.join(world.work, "operator")
    subprocess.run([world.args.app, "--task", "pencil", "--seed", "1", "--duration", "10", "--record", prefix,
                    "--quiet", "--no-plots", "--out", os.path.join(world.work, "recording")],
                   check=True, stdout=subprocess.DEVNULL)
    return prefix + "-pencil-s1.txt"


def read_run(folder):
    episodes = [d for d in os.listdir(folder) if os.path.isdir(os.path.join(folder, d))]
    if len(episodes) != 1:
        sys.exit(f"{folder}: {len(episodes)} episodes, expected 1")
    episode = os.path.join(folder, episodes[0])
    with open(os.path.join(episode, "ticks.csv")) as f:
        ticks = list(csv.DictReader(f))
    with open(os.path.join(episode, "events.csv")) as f:
        events = list(csv.DictReader(f))
    return ticks, events


def stream_stops(events):
    """When the stream went silent, from the source's notes [s]."""
    return [float(e["detail"].split("t=")[1].split()[0]) for e in events
            if e["kind"] == "link" and e["detail"].startswith("stream: no message since t=")]


def run_checker(world, folder):
    done = subprocess.run([world.args.check, folder], capture_output=True, text=True)
    check(done.returncode == 0, f"duet-check-run {folder}: {done.stdout.strip()} {done.stderr.strip()}")


def follow(world):
    replay = record_replay(world)
    world.icestorm()
    run = os.path.join(world.work, "run")
    app = world.start("duet-teleop", [world.args.app, "--source", "ice", "--driver", "sim-ice", "--task", "pencil",
                                      "--duration", "12", "--robocomp", world.robocomp, "--out", run, "--quiet",
                                      "--no-plots"])
    check(wait_subscribed(world, 30), "duet-teleop subscribed to VRControllerPub")
    listener = world.start("haptics", [sys.executable, world.args.frontend, "--robocomp", world.robocomp,
                                       "--listen", "9", "--haptics-log", os.path.join(world.work, "haptics.json")])
    frontend = world.start("frontend", [sys.executable, world.args.frontend, "--replay", replay,
                                        "--robocomp", world.robocomp])
    time.sleep(7.0)
    frontend.kill()  # the publisher dies mid-stream
    check(app.wait(60) == 0, "duet-teleop --source ice --driver sim-ice exits 0: " + world.log("duet-teleop")[-400:])
    listener.wait(30)
    ticks, events = read_run(run)
    active = {arm: [r for r in ticks if r["state_" + arm] == "ACTIVE"] for arm in ("l", "r")}
    for arm in ("l", "r"):
        check(len(active[arm]) > 1500, f"arm {arm} ACTIVE for {len(active[arm])} ticks (> 1.5 s)")
        errors = sorted(float(r["track_err_" + arm + "_m"]) for r in active[arm][500:]
                        if r["track_err_" + arm + "_m"] != "nan")
        median = errors[len(errors) // 2] if errors else math.inf
        check(median < 0.03, f"arm {arm} follows the operator: median tool error {median * 100:.2f} cm (< 3 cm)")
        q = [[float(r[f"q_{arm}{j}"]) for j in range(7)] for r in ticks]
        travel = max(max(abs(a[j] - q[0][j]) for a in q) for j in range(7))
        check(travel > 0.05, f"arm {arm} moved: {travel:.3f} rad in its busiest joint")
    with open(os.path.join(world.work, "haptics.json")) as f:
        haptics = json.load(f)
    check(haptics["haptics"] > 100, f"haptics came back on the topic: {haptics['haptics']} sendHaptics")
    buzzing = sum(1 for r in ticks if float(r["haptic_l"]) > 0 or float(r["haptic_r"]) > 0)
    check((haptics["nonzero"] > 0) == (buzzing > 0),
          f"haptics: {haptics['nonzero']} non-zero sendHaptics received, {buzzing} ticks with a non-zero intensity")
    # The publisher died at about 7 s (a stall of the loaded machine before
    # it may have stopped the arms first: then that silence is the one judged).
    silences = stream_stops(events)
    check(bool(silences), "the source noted when the stream stopped")
    for arm in ("left", "right"):
        stops = [float(e["t_s"]) for e in events if e["kind"] == "fsm" and e["arm"] == arm
                 and e["detail"] == "ACTIVE -> SAFE-STOP: heartbeat timeout"]
        check(bool(stops), f"{arm} arm: SAFE-STOP on the heartbeat timeout")
        if not stops or not silences:
            continue
        last = max([s for s in silences if s <= stops[0]], default=-math.inf)
        delay = stops[0] - last
        check(HEARTBEAT_TIMEOUT_S - 1e-9 <= delay <= HEARTBEAT_TIMEOUT_S + PERIOD_S + 1e-9,
              f"{arm} SAFE-STOP {delay * 1000:.3f} ms after the last message (timeout 100 ms + one 1 ms tick)")
        check(all(r["state_" + arm[0]] != "ACTIVE" for r in ticks if float(r["t_s"]) >= stops[0]),
              f"{arm} arm: never ACTIVE again after the stream stopped")
    run_checker(world, run)


def malformed(world):
    replay = record_replay(world)
    world.icestorm()
    world.start("serve", [world.args.app, "--serve-arms", "--task", "pencil", "--duration", "40",
                          "--robocomp", world.robocomp])
    check(wait_port(world.left_port, 30) and wait_port(world.right_port, 30), "the arms are served")
    run = os.path.join(world.work, "run")
    app = world.start("duet-teleop", [world.args.app, "--source", "ice", "--driver", "ice", "--task", "pencil",
                                      "--duration", "30", "--robocomp", world.robocomp, "--out", run, "--quiet",
                                      "--no-plots"])
    check(wait_subscribed(world, 30), "duet-teleop subscribed to VRControllerPub")
    frontend = world.start("frontend", [sys.executable, world.args.frontend, "--replay", replay, "--robocomp",
                                        world.robocomp, "--stop-after", "9.5", "--still", "--inject", "nan@2",
                                        "--inject", "quaternion@4", "--inject", "range@6"])
    time.sleep(8.0)  # the arms engaged again after the last injection (6 s + 0.3 s + the engage hold)
    app.send_signal(signal.SIGTERM)  # Ctrl-C's twin: the arms are brought to rest, then duet-teleop exits
    check(app.wait(60) == 0, "duet-teleop --source ice --driver ice exits 0 on SIGTERM: " +
          world.log("duet-teleop")[-400:])
    frontend.wait(30)
    ticks, events = read_run(run)
    ends = [float(e["t_s"]) for e in events if e["detail"].startswith("the episode ends")]
    check(len(ends) == 1, "SIGTERM ends the episode, the arms brought to rest")
    if ends:
        before = [r for r in ticks if float(r["t_s"]) < ends[0]]
        check(bool(before) and before[-1]["state_l"] == "ACTIVE" and before[-1]["state_r"] == "ACTIVE",
              "both arms were ACTIVE when SIGTERM came")
        last = ticks[-1]
        check(all(float(last[f"qd_{a}{j}"]) == 0.0 for a in "lr" for j in range(7))
              and last["state_l"] != "ACTIVE" and last["state_r"] != "ACTIVE",
              f"the last command is zero and no arm is ACTIVE (t={last['t_s']} s)")
    by_t = {round(float(r["t_s"]), 6): r for r in ticks}
    for reason in ("left pose.x: not finite", "left pose.quaternion: not a unit quaternion",
                   "left pose.x, y, z: out of range"):
        notes = [e for e in events if e["kind"] == "link" and e["detail"] == "refused sendPoses: " + reason]
        check(len(notes) == 1, f"logged once: refused sendPoses: {reason} ({len(notes)} times)")
        if not notes:
            continue
        t = float(notes[0]["t_s"])
        for arm, key in (("left", "l"), ("right", "r")):
            before = by_t.get(round(t - PERIOD_S, 6))
            at = by_t.get(round(t, 6))
            check(before is not None and before["state_" + key] == "ACTIVE",
                  f"{reason}: the {arm} arm was ACTIVE before it came")
            check(at is not None and at["state_" + key] == "SAFE-STOP",
                  f"{reason}: the {arm} arm is in SAFE-STOP at the tick it came (t={t:.3f} s)")
    run_checker(world, run)


def served(world):
    world.start("serve", [world.args.app, "--serve-arms", "--task", "pencil", "--duration", "30",
                          "--robocomp", world.robocomp])
    check(wait_port(world.left_port, 30), "the left arm is served")
    Ice, _, K = ice_modules(world.args.slice)
    with Ice.initialize() as ic:
        arm = K.KinovaArmPrx.checkedCast(ic.stringToProxy(f"kinovaarm:tcp -h 127.0.0.1 -p {world.left_port}"))

        def angle(j):
            return arm.getJointsState().joints[j].angle

        def move(speeds, seconds):
            until = time.monotonic() + seconds
            while time.monotonic() < until:
                arm.moveJointsWithSpeed(K.TJointSpeeds(speeds))
                time.sleep(0.005)

        # robocomp.json's units: angles in degrees, speeds in rad/s (RoboComp's C++ Kinova component).
        ten_deg_s = math.radians(10.0)
        a0 = angle(0)
        move([ten_deg_s, 0, 0, 0, 0, 0, 0], 1.0)  # 10 deg/s on the base joint for 1 s
        moved = angle(0) - a0
        check(7.0 < moved < 11.0, f"10 deg/s for 1 s moves the base joint {moved:.2f} deg (the arm follows speeds)")
        for name, bad in (("wrong length", [ten_deg_s, 0, 0]), ("not finite", [float("nan")] + [0.0] * 6),
                          ("out of range", [100.0] + [0.0] * 6)):
            move([ten_deg_s, 0, 0, 0, 0, 0, 0], 0.3)
            arm.moveJointsWithSpeed(K.TJointSpeeds(bad))
            time.sleep(0.05)  # the arm brakes (its own dynamics) …
            a1 = angle(0)
            time.sleep(0.2)   # … then stays: the refused command is not applied
            drift = abs(angle(0) - a1)
            check(drift < 0.05, f"after a {name} command the base joint stays put: {drift:.4f} deg in 0.2 s")
    world.stop_all()
    log = world.log("serve")
    for what in ("jointSpeeds: wrong length", "jointSpeeds[0]: not finite", "jointSpeeds[0]: out of range"):
        check("left arm: refused moveJointsWithSpeed: " + what in log, f"served arms logged: {what}")


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("mode", choices=["follow", "malformed", "served"])
    for name in ("--app", "--check", "--frontend", "--slice", "--work"):
        parser.add_argument(name, required=True)
    args = parser.parse_args()
    world = World(args)
    try:
        {"follow": follow, "malformed": malformed, "served": served}[args.mode](world)
    finally:
        world.stop_all()
    if failures:
        print(f"{len(failures)} check(s) failed", flush=True)
        for name, _ in world.procs:
            print(f"--- {name}.log (end) ---\n" + world.log(name)[-3000:], flush=True)
        sys.exit(1)
    print("all checks passed")


if __name__ == "__main__":
    main()
