#!/usr/bin/env python3
"""The official Franka client judges the fake Franka: pylibfranka 0.21.3 (libfranka 0.21.3, FCI
protocol 10) connects to `rt_controller fake-franka --protocol 10`, reads the state, checks the
pose against the joints through the FR3's URDF (its own forward kinematics here, from the joint
origins — not the fake's DH table), drives the Hand, runs libfranka's Cartesian example out to
its far end and the first half of its joint example, each with libfranka's defaults, and checks
where the arm ends. Prints one JSON line of figures; exits 1 naming the first check that fails.

    python judge_fake_franka.py ADDRESS URDF
"""
import json
import math
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pylibfranka as franka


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


def column_major(values):
    return np.array(values, dtype=float).reshape(4, 4).T


def mismatch(chain, state):
    """How far O_T_EE lies from the joints' pose through the URDF (m, rad)."""
    fk = flange_pose(chain, state.q) @ column_major(state.F_T_EE)
    pose = column_major(state.O_T_EE)
    dr = fk[:3, :3].T @ pose[:3, :3]
    # atan2 of the rotation's sine and cosine: acos of the trace alone turns the f32 rounding
    # on the wire (1e-7) into 1e-4 rad.
    sine = 0.5 * np.linalg.norm([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0], dr[1, 0] - dr[0, 1]])
    angle = math.atan2(sine, 0.5 * (np.trace(dr) - 1))
    return float(np.linalg.norm(fk[:3, 3] - pose[:3, 3])), angle


def gravity_f32():
    # The base acceleration at rest as the robot reports it, rounded to f32 on the wire.
    return float(np.float32(-9.81))


def fail(what):
    print(f"judge: {what}", file=sys.stderr)
    sys.exit(1)


def cartesian_example(robot, chain, worst):
    """libfranka's generate_cartesian_pose_motion out to its far end: 0.3 m along x and down,
    from rest to rest in 5 s; the distance from its target at the end (m)."""
    control = robot.start_cartesian_pose_control(franka.ControllerMode.JointImpedance)
    time, start = 0.0, None
    while True:
        state, period = control.readOnce()
        time += period.to_sec()
        if start is None:
            start = list(state.O_T_EE_c)
        worst.append(mismatch(chain, state))
        angle = math.pi / 4 * (1 - math.cos(math.pi / 5.0 * min(time, 5.0)))
        pose = list(start)
        pose[12] += 0.3 * math.sin(angle)
        pose[14] += 0.3 * (math.cos(angle) - 1)
        command = franka.CartesianPose(pose)
        if time >= 5.0:
            command.motion_finished = True
            control.writeOnce(command)
            break
        control.writeOnce(command)
    end = robot.read_once().O_T_EE
    target = np.array([start[12] + 0.3, start[13], start[14] - 0.3])
    return float(np.linalg.norm(np.array(end[12:15]) - target))


def joint_example(robot, chain, worst):
    """The first half of libfranka's generate_joint_position_motion: joints 4, 5 and 7 turn by
    π/4 in 2.5 s from rest to rest; the largest joint error at the end (rad)."""
    control = robot.start_joint_position_control(franka.ControllerMode.JointImpedance)
    time, start, goal = 0.0, None, None
    while True:
        state, period = control.readOnce()
        time += period.to_sec()
        if start is None:
            start = list(state.q_d)
        worst.append(mismatch(chain, state))
        delta = math.pi / 8 * (1 - math.cos(math.pi / 2.5 * min(time, 2.5)))
        goal = [q + (delta if j in (3, 4, 6) else 0.0) for j, q in enumerate(start)]
        command = franka.JointPositions(goal)
        if time >= 2.5:
            command.motion_finished = True
            control.writeOnce(command)
            break
        control.writeOnce(command)
    end = robot.read_once().q
    return max(abs(a - b) for a, b in zip(end, goal))


def main():
    address, urdf = sys.argv[1], sys.argv[2]
    chain = urdf_chain(urdf)
    robot = franka.Robot(address, franka.RealtimeConfig.kIgnore)
    state = robot.read_once()
    at_rest = mismatch(chain, state)
    if at_rest[0] > 1e-4 or at_rest[1] > math.radians(0.01):
        fail(f"at rest O_T_EE is {at_rest[0] * 1e3:.3f} mm / {math.degrees(at_rest[1]):.4f}° "
             "from the joints' pose")
    if list(state.O_ddP_O) != [0.0, 0.0, gravity_f32()]:
        fail(f"base acceleration {list(state.O_ddP_O)}, not gravity at rest")

    gripper = franka.Gripper(address)
    if not gripper.homing():
        fail("homing failed")
    max_width = gripper.read_once().max_width
    if not gripper.move(0.04, 0.1):
        fail("the Hand did not move to 4 cm")
    width = gripper.read_once().width

    worst = []
    cartesian_error = cartesian_example(robot, chain, worst)
    robot.automatic_error_recovery()
    joint_error = joint_example(robot, chain, worst)
    worst_m = max(w[0] for w in worst)
    worst_rad = max(w[1] for w in worst)
    figures = {
        "client": "pylibfranka " + getattr(franka, "__version__", "0.21.3"),
        "fk_worst_mm": worst_m * 1e3,
        "fk_worst_deg": math.degrees(worst_rad),
        "cartesian_end_error_mm": cartesian_error * 1e3,
        "joint_end_error_rad": joint_error,
        "gripper_width_m": width,
        "gripper_max_width_m": max_width,
        "cycles": len(worst),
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
