"""Physical constants of the bricklaying cell: the one place every module reads them from.

World frame: the robot's base_link sits at the origin on the floor (z up); at q = 0 the arm
points along +x. Lengths in metres, angles in radians unless a name says `_deg`.
"""

from __future__ import annotations

import numpy as np

# --- ABB IRB2600-20/1.65 (FACTS.md; joint_2/joint_3 limits corrected to ABB's ranges) ---
JOINT_NAMES = ("joint_1", "joint_2", "joint_3", "joint_4", "joint_5", "joint_6")
JOINT_LOWER = np.array([-3.1416, -1.658, -3.142, -6.981, -2.094, -6.981])
JOINT_UPPER = np.array([3.1416, 2.705, 1.309, 6.981, 2.094, 6.981])
JOINT_MAX_SPEED = np.array([3.054, 3.054, 3.054, 6.283, 6.283, 8.727])  # rad/s, rated
TOOL0_AT_ZERO = np.array([1.030, 0.0, 1.260])  # tool0 position at q = 0, base frame
# the serial chain (FACTS.md; every joint origin has rpy = 0): joint k's origin in its parent
# link's frame and its axis; tool0 is the flange turned by pi/2 about y (w, x, y, z)
JOINT_ORIGINS = np.array([
    [0.0, 0.0, 0.445], [0.15, 0.0, 0.0], [0.0, 0.0, 0.7],
    [0.0, 0.0, 0.115], [0.795, 0.0, 0.0], [0.085, 0.0, 0.0],
])
JOINT_AXES = np.array([
    [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 1.0, 0.0],
    [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0],
])
TOOL0_QUAT = np.array([np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0])

# --- Brick: 230 x 113 x 59 mm, clay at about 1900 kg/m^3 ---
BRICK_SIZE = np.array([0.230, 0.113, 0.059])  # full extents: length, width, height
BRICK_HALF = BRICK_SIZE / 2.0
BRICK_MASS = 2.9  # kg (assumed, FACTS.md)

# --- Wall layout: the same for every design so batched code has fixed shapes ---
BRICKS_PER_COURSE = 6
COURSES = 3
N_WALL_BRICKS = BRICKS_PER_COURSE * COURSES

# --- OnRobot 2FGP20-like gripper on tool0 (tool0 z is the approach axis) ---
GRIPPER_BASE_SIZE = np.array([0.115, 0.070, 0.119])  # x, y, z (z along the tool axis)
GRIPPER_MASS = 1.4
# Distance along tool0 z from tool0 to the tool centre point, where the held brick's centre
# sits: gripper base length plus the fingertip reach down to the brick's mid-height.
TCP_OFFSET = 0.160
GRIPPER_MAX_APERTURE = 0.140  # fingers fully open, > 0.113 brick width

# --- Brick pile (scripted pick) and the post-pick configuration episodes start from ---
PILE_POSITION = np.array([0.0, -0.95, 0.0])  # floor point under the pile's centre
PILE_LAYERS = 4  # bricks stacked in the pile (visual + pick height)

# --- RealSense D456-like camera, fixed above the wall area looking straight down ---
CAMERA_POSITION = np.array([1.0, 0.0, 2.0])
CAMERA_FOVY_DEG = 58.0  # depth vertical field of view
DEPTH_MIN = 0.30  # m, below the D455's minimum depth the sensor reports nothing
DEPTH_MAX = 3.0  # m, clip: nothing in the cell is farther from the camera

# --- RealSense D405 on the gripper, looking down past the held brick at the course below ---
# Optics from Intel's RealSense D405 datasheet: depth FOV 87 x 58 deg (H x V), ideal range 7 to
# 50 cm, min-Z about 7 cm, depth accuracy +-2% at 50 cm, RGB from the same global-shutter
# imager (so RGB and depth share the FOV), body 42 x 42 x 23 mm. Its image spans the full
# 87 x 58 deg whatever the image size (the sensor's 848 x 480 resized to H x W: non-square
# pixels), the 87 deg along the brick's length (tcp x), so that both its ends are in view.
# Mounted (no geom: a camera changes no dynamics and no other image) on a bracket out from the
# gripper base's +y face, beyond the +y finger, its lens WRIST_CAMERA_POSITION in gripper_base's
# frame (tool0's: z the approach axis, the tcp at z = TCP_OFFSET), tilted WRIST_CAMERA_TILT_DEG
# about gripper x towards the brick. The gripper base sits on the brick's top face (11.5 mm
# above it, 70 mm wide), so no camera sees that face's middle; from out here it sees the
# brick's +y side face end to end (the +y finger hides its middle 5 cm), its top face past the
# base at both ends, and below them the course the brick goes on (its side face in the same
# plane, one brick thick), the gap between the two being the height above it.
WRIST_CAMERA_POSITION = np.array([0.0, 0.13, 0.02])
WRIST_CAMERA_TILT_DEG = 30.0
WRIST_CAMERA_FOVY_DEG = 58.0  # across the brick (tcp y)
WRIST_CAMERA_FOVX_DEG = 87.0  # along the brick (tcp x)
# the wrist image's depth clip: nearer than the D405's min-Z reads nothing (byte 0, as the
# sensor reports 0); 1 m keeps the course below in range from the start of the approach
# (3.7 mm per byte, within the noise of 2% at 20 cm), where 3 m would waste 2/3 of the bytes
WRIST_DEPTH_MIN = 0.07
WRIST_DEPTH_MAX = 1.0

# --- Where the unused mocap bodies wait: far below the floor, PARK_PITCH apart along x, never
# seen or touched. The model (models/build_mjcf.py: scene.xml's bodies and both keyframes) holds
# the wall bricks at SCENE_WALL_PARK and the setting-out marks at SCENE_MARK_PARK; every reset
# (bricklax.sim.world.parked_positions: the env, the scripted pick's MuJoCo data, the PyBullet
# reference) moves the unplaced wall bricks to WALL_PARK instead. Two rows, not one, because
# scene.xml and the recorded numbers were each made with their own: moving either changes them.
N_SETOUT_MARKS = BRICKS_PER_COURSE + 1  # a chalk line per first-course brick, and a start mark
PARK_PITCH = 0.5  # m between neighbours


def parked_row(n: int, start) -> np.ndarray:
    """(n, 3) points PARK_PITCH apart along x from `start` (3,)."""
    x = np.arange(n) * PARK_PITCH + start[0]
    return np.stack([x, np.full_like(x, start[1]), np.full_like(x, start[2])], axis=-1)


WALL_PARK = parked_row(N_WALL_BRICKS, (-4.0, 6.0, -2.0))
SCENE_WALL_PARK = parked_row(N_WALL_BRICKS, (0.0, 0.0, -5.0))
SCENE_MARK_PARK = parked_row(N_SETOUT_MARKS, (0.0, 3.0, -5.0))

# --- Additions for the models (models/build_urdf.py, models/build_mjcf.py) ---
GRIPPER_STROKE = 0.040  # per finger from fully open: aperture 0.140 down to 0.060
GRIPPER_FORCE = 150.0  # N, squeeze force limit of the `gripper` actuator (assumed, FACTS.md)
# `gripper` actuator control = total closing travel (both fingers) = 0.140 - aperture, metres.
GRIPPER_CTRL_OPEN = 0.0
GRIPPER_CTRL_CLOSED = 2 * GRIPPER_STROKE  # commands past the brick: squeezes at GRIPPER_FORCE
GRIPPER_CTRL_ON_BRICK = GRIPPER_MAX_APERTURE - BRICK_SIZE[1]  # fingers just touching the brick
# the pads have let go of the brick once the aperture clears its width by this much
PAD_CLEARANCE = 0.002
POST_PICK_LIFT = 0.35  # tcp height above the pile's top face in the post_pick keyframe
Q_HOME = np.zeros(6)  # arm straight up and forward: tool0 at TOOL0_AT_ZERO
# Arm holding the brick POST_PICK_LIFT above the pile top, tool0 z = world -z, brick length along
# world x; from the damped-least-squares IK in models/build_mjcf.py (which checks it on rebuild).
Q_POST_PICK = np.array(
    [-1.5707963265, 0.0851977683860, 0.456637462410, 0.0, 1.028961096, 1.570796329]
)
