#!/usr/bin/env python3
"""Franka clients that no one here wrote judge the fake Franka. Each connects to
`rt_controller fake-franka`, reads the state, checks the pose against the joints through the
FR3's URDF (its own forward kinematics here, from the joint origins — not the fake's DH
table; the Panda's chain is the same), drives the Hand, runs a 0.3 m Cartesian motion and a
joint motion with the client's defaults, and checks where the arm ends. Prints one JSON line
of figures; exits 1 naming the first check that fails.

- `pylibfranka` (pylibfranka 0.21.3: the official libfranka 0.21.3, FCI protocol 10):
  libfranka's Cartesian example out to its far end and the first half of its joint example,
  through its readOnce/writeOnce loop.
- `franka-rs` (franka-rs 0.4.0's Python wheel: protocol 10, or 5 with a Panda): its target
  loops with the robot's own controller tracking them (`backend="robot"`, libfranka's rate
  limiter on, as the wheel sets it), a target 0.3 m away, then the same joint goal.

    python judge_fake_franka.py ADDRESS URDF [pylibfranka|franka-rs]
"""
import json
import math
import sys
import time
import xml.etree.ElementTree as ET

import numpy as np


def rpy_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def axis_angle(axis, angle):
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def urdf_chain(path):
    """The FR3's joint1..joint8 as (origin 4×4, axis or None for the fixed flange)."""
    joints = {j.get("name"): j for j in ET.parse(path).getroot().iter("joint")}
    chain = []
    for n in range(1, 9):
        j = joints[f"joint{n}"]
        o = j.find("origin")
        t = np.eye(4)
        t[:3, :3] = rpy_matrix(*map(float, o.get("rpy", "0 0 0").split()))
        t[:3, 3] = list(map(float, o.get("xyz", "0 0 0").split()))
        a = j.find("axis")
        chain.append((t, None if j.get("type") == "fixed" else
                      np.array(list(map(float, a.get("xyz").split())))))
    return chain


def flange_pose(chain, q):
    t = np.eye(4)
    for (origin, axis), angle in zip(chain, list(q) + [0.0]):
        t = t @ origin
        if axis is not None:
            r = np.eye(4)
            r[:3, :3] = axis_angle(axis, angle)
            t = t @ r
    return t


def pose_matrix(values):
    """A pose as a 4×4 matrix: libfranka's flat column-major 16 (pylibfranka) or a matrix
    already (franka-rs)."""
    values = np.asarray(values, dtype=float)
    return values if values.shape == (4, 4) else values.reshape(4, 4).T


def mismatch(chain, state):
    """How far O_T_EE lies from the joints' pose through the URDF (m, rad)."""
    fk = flange_pose(chain, state.q) @ pose_matrix(state.F_T_EE)
    pose = pose_matrix(state.O_T_EE)
    dr = fk[:3, :3].T @ pose[:3, :3]
    # atan2 of the rotation's sine and cosine: acos of the trace alone turns the f32 rounding
    # on the wire (1e-7) into 1e-4 rad.
    sine = 0.5 * np.linalg.norm([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0], dr[1, 0] - dr[0, 1]])
    angle = math.atan2(sine, 0.5 * (np.trace(dr) - 1))
    return float(np.linalg.norm(fk[:3, 3] - pose[:3, 3])), angle


def fail(what):
    print(f"judge: {what}", file=sys.stderr)
    sys.exit(1)


def run_motion(control, chain, worst, seconds, command_at):
    """libfranka's readOnce/writeOnce loop: `command_at(first, time)` gives each cycle's command
    from the motion's first state until `seconds`, the last one marked finished; every state's
    pose checked against its joints (into `worst`). Returns the first state."""
    time, first = 0.0, None
    while True:
        state, period = control.readOnce()
        time += period.to_sec()
        if first is None:
            first = state
        worst.append(mismatch(chain, state))
        command = command_at(first, min(time, seconds))
        if time >= seconds:
            command.motion_finished = True
            control.writeOnce(command)
            return first
        control.writeOnce(command)


def cartesian_example(franka, robot, chain, worst):
    """libfranka's generate_cartesian_pose_motion out to its far end: 0.3 m along x and down,
    from rest to rest in 5 s; the distance from its target at the end (m)."""
    def command_at(first, time):
        angle = math.pi / 4 * (1 - math.cos(math.pi / 5.0 * time))
        pose = list(first.O_T_EE_c)
        pose[12] += 0.3 * math.sin(angle)
        pose[14] += 0.3 * (math.cos(angle) - 1)
        return franka.CartesianPose(pose)

    control = robot.start_cartesian_pose_control(franka.ControllerMode.JointImpedance)
    start = list(run_motion(control, chain, worst, 5.0, command_at).O_T_EE_c)
    end = robot.read_once().O_T_EE
    target = np.array([start[12] + 0.3, start[13], start[14] - 0.3])
    return float(np.linalg.norm(np.array(end[12:15]) - target))


def joint_goal(first, time):
    """The first half of libfranka's joint example at `time`: joints 4, 5 and 7 on their way
    to π/4 from where they started."""
    delta = math.pi / 8 * (1 - math.cos(math.pi / 2.5 * time))
    return [q + (delta if j in (3, 4, 6) else 0.0) for j, q in enumerate(first.q_d)]


def joint_example(franka, robot, chain, worst):
    """The first half of libfranka's generate_joint_position_motion: joints 4, 5 and 7 turn by
    π/4 in 2.5 s from rest to rest; the largest joint error at the end (rad)."""
    control = robot.start_joint_position_control(franka.ControllerMode.JointImpedance)
    first = run_motion(control, chain, worst, 2.5,
                       lambda first, time: franka.JointPositions(joint_goal(first, time)))
    goal = joint_goal(first, 2.5)
    end = robot.read_once().q
    return max(abs(a - b) for a, b in zip(end, goal))


def check_at_rest(chain, state, gravity):
    """The pose against the joints, and the base acceleration exactly (0, 0, `gravity`): −9.81
    as the robot reports it at rest, rounded to f32 on protocol 10's wire."""
    at_rest = mismatch(chain, state)
    if at_rest[0] > 1e-4 or at_rest[1] > math.radians(0.01):
        fail(f"at rest O_T_EE is {at_rest[0] * 1e3:.3f} mm / {math.degrees(at_rest[1]):.4f}° "
             "from the joints' pose")
    if [float(a) for a in state.O_ddP_O] != [0.0, 0.0, gravity]:
        fail(f"base acceleration {list(state.O_ddP_O)}, not gravity at rest")


def check_hand(gripper):
    """Homing, then a move to 4 cm; the Hand's (width, max width)."""
    if not gripper.homing():
        fail("homing failed")
    max_width = gripper.read_once().max_width
    # pylibfranka's move answers a bool, franka-rs's None (it raises on failure).
    if gripper.move(0.04, 0.1) is False:
        fail("the Hand did not move to 4 cm")
    return gripper.read_once().width, max_width


def with_pylibfranka(address, chain):
    """(client, Cartesian end error m, joint end error rad, FK mismatches, Hand width, max)."""
    import pylibfranka as franka
    robot = franka.Robot(address, franka.RealtimeConfig.kIgnore)
    check_at_rest(chain, robot.read_once(), float(np.float32(-9.81)))
    width, max_width = check_hand(franka.Gripper(address))
    worst = []
    cartesian_error = cartesian_example(franka, robot, chain, worst)
    robot.automatic_error_recovery()
    joint_error = joint_example(franka, robot, chain, worst)
    client = "pylibfranka " + getattr(franka, "__version__", "0.21.3")
    return client, cartesian_error, joint_error, worst, width, max_width


def settle(targets, chain, worst, reached, seconds=20.0):
    """Samples the running loop's state (each checked against its joints) until `reached`
    holds for it, then stops the loop (which settles on the target)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        state = targets.state()
        worst.append(mismatch(chain, state))
        if reached(state):
            break
        time.sleep(0.002)
    targets.stop()


def with_franka_rs(address, chain):
    """The same figures through franka-rs's Python target loops."""
    import franka
    robot = franka.Robot(address, realtime="ignore")
    start = robot.read_once()
    check_at_rest(chain, start, float(np.float32(-9.81)) if robot.server_version >= 10 else -9.81)
    width, max_width = check_hand(robot.gripper())
    worst = []
    pose = pose_matrix(start.O_T_EE)
    goal = pose[:3, 3] + [0.3, 0.0, -0.3]
    # Its defaults but for the guard on how far the arm may stray from the start (0.3 m):
    # the target lies 0.42 m away.
    with robot.cartesian_targets(backend="robot", max_deviation=0.5) as arm:
        arm.move_to(list(goal))
        settle(arm, chain, worst,
               lambda s: np.linalg.norm(pose_matrix(s.O_T_EE)[:3, 3] - goal) < 1e-4)
    after = robot.read_once()
    cartesian_error = float(np.linalg.norm(pose_matrix(after.O_T_EE)[:3, 3] - goal))
    q_goal = joint_goal(after, 2.5)
    with robot.joint_targets(backend="robot") as arm:
        arm.move_to(q_goal)
        settle(arm, chain, worst, lambda s: max(abs(a - b) for a, b in zip(s.q, q_goal)) < 1e-5)
    joint_error = max(abs(a - b) for a, b in zip(robot.read_once().q, q_goal))
    client = "franka-rs " + franka.__version__ + f" (protocol {robot.server_version})"
    return client, cartesian_error, joint_error, worst, width, max_width


def main():
    address, urdf = sys.argv[1], sys.argv[2]
    client = sys.argv[3] if len(sys.argv) > 3 else "pylibfranka"
    judge = {"pylibfranka": with_pylibfranka, "franka-rs": with_franka_rs}[client]
    client, cartesian_error, joint_error, worst, width, max_width = judge(address, urdf_chain(urdf))
    worst_m = max(w[0] for w in worst)
    worst_rad = max(w[1] for w in worst)
    figures = {
        "client": client,
        "fk_worst_mm": worst_m * 1e3,
        "fk_worst_deg": math.degrees(worst_rad),
        "cartesian_end_error_mm": cartesian_error * 1e3,
        "joint_end_error_rad": joint_error,
        "gripper_width_m": width,
        "gripper_max_width_m": max_width,
        "states_checked": len(worst),
    }
    print(json.dumps(figures))
    if cartesian_error > 1e-3:
        fail(f"the Cartesian example ended {cartesian_error * 1e3:.3f} mm from its target")
    if joint_error > 1e-4:
        fail(f"the joint example ended {joint_error:.2e} rad from its goal")
    if worst_m > 1e-4 or worst_rad > math.radians(0.01):
        fail(f"O_T_EE left the joints' pose by {worst_m * 1e3:.3f} mm / "
             f"{math.degrees(worst_rad):.4f}° during a motion")
    if abs(width - 0.04) > 1e-4:
        fail(f"the Hand is at {width} m, not 0.04 m")


if __name__ == "__main__":
    main()
