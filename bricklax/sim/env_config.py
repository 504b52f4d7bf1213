"""The environment's settings (`EnvConfig`), validated on construction, and their choices."""

from __future__ import annotations

import dataclasses

import mujoco

from bricklax.sim import cell, engine, render, reward


@dataclasses.dataclass(frozen=True)
class PhysicsMode:
    """What an `EnvConfig.wall_contacts` mode compiles into the model and what the collision
    test then reads analytically (`model.load_model`, `held_brick.collides`)."""

    wall_pairs: bool  # MJX contact pairs of the held brick with the wall bricks
    held_pairs: bool  # any contact pairs of the held brick (finger pads, floor)
    rigid_grasp: bool  # the brick a rigid part of the gripper (no weld, no gripper actuator)

    @property
    def analytic_wall(self) -> bool:
        """Collisions with the wall read from the boxes' separating-axis depth."""
        return not self.wall_pairs

    @property
    def analytic_floor(self) -> bool:
        """Touching the floor reads from the brick's lowest corner below z = 0."""
        return not self.held_pairs


# each EnvConfig.wall_contacts mode, decoded once (the field's comment says what each does)
PHYSICS_MODES = {
    "physics": PhysicsMode(wall_pairs=True, held_pairs=True, rigid_grasp=False),
    "analytic": PhysicsMode(wall_pairs=False, held_pairs=True, rigid_grasp=False),
    "kinematic": PhysicsMode(wall_pairs=False, held_pairs=False, rigid_grasp=False),
    "rigid": PhysicsMode(wall_pairs=False, held_pairs=False, rigid_grasp=True),
}
WALL_CONTACT_MODES = tuple(PHYSICS_MODES)
# the episode's end rule: the tolerance (m, deg) within which a brick at rest is placed
SUCCESS_RULES = {
    "paper": (reward.SUCCESS_POSITION_M, reward.SUCCESS_ANGLE_DEG),
    "strict": (reward.STRICT_POSITION_M, reward.STRICT_ANGLE_DEG),
}
RENDER_METHODS = (*render.NEAREST_METHODS, "pallas", "auto")
# which cameras the observation's image holds: the static D456 above the wall, the D405 on the
# gripper, or both (their RGB-D channels stacked: (H, W, 8))
CAMERAS = ("static", "wrist", "both")
INTEGRATORS = {
    "": None,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


def _raise_invalid(cfg, checks) -> None:
    """A ValueError naming the first field whose check failed and what it allows."""
    for name, (ok, allowed) in checks.items():
        if not ok:
            kind = type(cfg).__name__
            raise ValueError(
                f"{kind}.{name} = {getattr(cfg, name)!r} is invalid (allowed: {allowed})")


def _one_of(value, choices) -> tuple[bool, str]:
    """(whether `value` is one of `choices`, the choices as an error lists them)."""
    return value in choices, ", ".join(repr(c) for c in choices)


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """What a real cell does not know exactly and the 17-d state does not show: where the brick
    sits in the gripper's jaws, and how noisy and how well placed the cameras are. Drawn per
    episode at reset (the grasp offset, the camera-pose jitter) or per image (the noise); all
    zero (the default, and the paper's setup) leaves the cell exact. docs/environment.md gives
    the model and its sources."""

    # the held brick's offset from the tool centre, uniform in +-these: along the brick's length
    # (tcp x), across it (tcp y, the jaws' closing direction) and in yaw about the tool axis
    grasp_along: float = 0.0  # m
    grasp_across: float = 0.0  # m
    grasp_yaw_deg: float = 0.0  # deg
    # depth noise, std as a fraction of the depth (stereo RGB-D: about 2% at the range limit,
    # the D405's and D455's datasheets), and the fraction of depth pixels that read nothing
    depth_noise: float = 0.0
    depth_dropout: float = 0.0
    rgb_noise: float = 0.0  # std of the RGB channels, in [0, 1] units
    # each camera's pose off its mount, uniform in +-these per episode (position m, angle deg
    # about each axis)
    camera_jitter: float = 0.0
    camera_jitter_deg: float = 0.0
    # the wall as built (bricklax.sim.as_built): the wall's frame set out off its design, its
    # anchor shifted uniform in +-wall_setout in x and y and turned +-wall_setout_yaw_deg, and
    # each brick already laid off its place (given the bricks before it) by +-laid_error along
    # and across its length, +-laid_height in its bed (upper courses) and +-laid_error_deg in
    # yaw. The state keeps the design as drawn: only the cameras see the wall as it stands
    wall_setout: float = 0.0  # m
    wall_setout_yaw_deg: float = 0.0  # deg
    laid_error: float = 0.0  # m
    laid_height: float = 0.0  # m
    laid_error_deg: float = 0.0  # deg
    # the setting-out marks on the slab (as_built.mark_poses): a site's, not an error, so
    # `scaled` keeps them (at 0 times the errors the wall stands on its design, still marked)
    setout_marks: bool = False

    def __post_init__(self):
        checks = {
            "grasp_along": (0.0 <= self.grasp_along <= 0.06, "0 to 0.06 m"),
            "grasp_across": (0.0 <= self.grasp_across <= 0.01, "0 to 0.01 m"),
            "grasp_yaw_deg": (0.0 <= self.grasp_yaw_deg <= 10.0, "0 to 10 deg"),
            "depth_noise": (0.0 <= self.depth_noise <= 0.2, "0 to 0.2"),
            "depth_dropout": (0.0 <= self.depth_dropout < 1.0, "0 to < 1"),
            "rgb_noise": (0.0 <= self.rgb_noise <= 0.5, "0 to 0.5"),
            "camera_jitter": (0.0 <= self.camera_jitter <= 0.05, "0 to 0.05 m"),
            "camera_jitter_deg": (0.0 <= self.camera_jitter_deg <= 5.0, "0 to 5 deg"),
            "wall_setout": (0.0 <= self.wall_setout <= 0.05, "0 to 0.05 m"),
            "wall_setout_yaw_deg": (0.0 <= self.wall_setout_yaw_deg <= 5.0, "0 to 5 deg"),
            "laid_error": (0.0 <= self.laid_error <= 0.01, "0 to 0.01 m"),
            "laid_height": (0.0 <= self.laid_height <= 0.005, "0 to 0.005 m"),
            "laid_error_deg": (0.0 <= self.laid_error_deg <= 3.0, "0 to 3 deg"),
        }
        _raise_invalid(self, checks)

    @property
    def grasp(self) -> bool:
        """Whether the grasp offset is drawn (else the brick sits exactly at the tool centre)."""
        return (self.grasp_along, self.grasp_across, self.grasp_yaw_deg) != (0.0, 0.0, 0.0)

    @property
    def wall(self) -> bool:
        """Whether the wall as built is modelled: the wall set out or its bricks laid off its
        design, or the setting-out marks on the slab (drawn whenever this is on)."""
        return self.setout_marks or any((self.wall_setout, self.wall_setout_yaw_deg,
                                         self.laid_error, self.laid_height, self.laid_error_deg))

    @property
    def camera(self) -> bool:
        """Whether the camera images are noisy or their poses jittered."""
        return any((self.depth_noise, self.depth_dropout, self.rgb_noise, self.camera_jitter,
                    self.camera_jitter_deg))

    def scaled(self, factor: float) -> Uncertainty:
        """The grasp offset's and the wall's ranges times `factor` (the camera's imperfections
        as they are): the offset-size sweep of eval.py --offset-scale."""
        return dataclasses.replace(self, grasp_along=self.grasp_along * factor,
                                   grasp_across=self.grasp_across * factor,
                                   grasp_yaw_deg=self.grasp_yaw_deg * factor,
                                   wall_setout=self.wall_setout * factor,
                                   wall_setout_yaw_deg=self.wall_setout_yaw_deg * factor,
                                   laid_error=self.laid_error * factor,
                                   laid_height=self.laid_height * factor,
                                   laid_error_deg=self.laid_error_deg * factor)


# the uncertainty of the vision preset: a brick taken from a pile sits up to 2 cm off along its
# length, 3 mm across and 3 deg in yaw; the cameras' noise after their datasheets, a few mm of
# mount jitter
DEFAULT_UNCERTAINTY = Uncertainty(grasp_along=0.02, grasp_across=0.003, grasp_yaw_deg=3.0,
                                  depth_noise=0.01, depth_dropout=0.02, rgb_noise=0.02,
                                  camera_jitter=0.003, camera_jitter_deg=0.3)
# the default uncertainty and the wall as built: set out within 15 mm and 1.5 deg of its design
# (a site's tape and string line, and the robot's base calibration), each laid brick within
# 3 mm, 1 mm in its bed and 1 deg of its place (the order of the policy's own errors)
AS_BUILT_UNCERTAINTY = dataclasses.replace(
    DEFAULT_UNCERTAINTY, wall_setout=0.015, wall_setout_yaw_deg=1.5, laid_error=0.003,
    laid_height=0.001, laid_error_deg=1.0, setout_marks=True)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Environment settings; validated on construction."""

    image_height: int = 64
    image_width: int = 64
    render: bool = True  # False: image is all zeros (physics-only benchmarks, state policies)
    substeps: int = 8  # physics steps per control step
    physics_dt: float = 0.0  # s per physics step; 0: the MJCF's 5 ms (control step = dt * substeps)
    solver_iterations: int = 0  # constraint-solver iterations (and line-search); 0: the MJCF's
    # (kept for benchmarks/env_throughput.py's solverN variants and tests/sim/test_env.py)
    # "": the MJCF's (Euler); "euler" or "implicitfast" (implicit in the actuator and joint
    # damping: stable at the longer physics steps where Euler is not; benchmarks/RESULTS.md)
    integrator: str = ""
    # compile the scene with MuJoCo's fusestatic (model.load_model): the same dynamics, a
    # shallower tree, a cheaper MJX step (benchmarks/RESULTS.md)
    fuse_static: bool = True
    max_steps: int = 64  # control steps before truncation (2.56 s; docs/environment.md: why not 50)
    settle_steps: int = 0  # control steps of settling after a success (0: end at success)
    collision_depth: float = 0.005  # m of penetration that counts as a collision
    rest_speed: float = 0.02  # m/s: below this (and rest_rate) the held brick is at rest
    rest_rate: float = 0.1  # rad/s
    # the end rule (SUCCESS_RULES): "paper" places a brick at rest within 0.15 m / 7 deg,
    # "strict" only within 10 mm / 2 deg
    success: str = "paper"
    # the reward (reward.step_reward): "paper" is eq. 1-4 and +1 on placing, "precision" adds
    # a term that keeps its slope near the target, "placement" is +1 on a strict placement
    # and +1 on a strict brick at the end of its settling (settle_steps > 0), nothing else
    reward: str = "paper"
    # reset draws k uniformly in [0, this); no caller, test or benchmark sets it below the
    # default (every brick), so it is the hook for a brick-index curriculum only
    curriculum_max_brick: int = cell.N_WALL_BRICKS
    auto_reset: bool = True  # False: a finished world keeps its terminal state (evaluation)
    # "physics": MJX contact pairs between the held brick and every wall brick (collisions read
    # from the contacts, settling possible); "analytic": those pairs are dropped and collisions
    # with the wall are the separating-axis depth of the two boxes (bricklax.sim.contact), much
    # cheaper per substep; no settling (the released brick would fall through the wall);
    # "kinematic": "analytic" and the held brick has no contact pairs at all (no finger pads,
    # no floor): the grasp weld alone carries it, and touching the floor is the analytic depth
    # of its lowest corner below z = 0. The cheapest physics; the same no-settling rule
    # "rigid": "kinematic" with the brick a rigid part of the gripper (model.rigid_grasp_spec:
    # no weld, fingers fixed closed, the arm's joint limits off, so no constraint rows and no
    # solver); the brick's pose is then its body's carried over the last substep by the new
    # joint velocities (held_brick_pose), its velocity its body's, not a free joint's
    wall_contacts: str = "physics"
    # how the ray caster visits the geoms: "scan" one at a time (render.nearest_hit),
    # "stacked" all of a kind at once, "pallas" every geom in one fused GPU kernel
    # (bricklax.sim.render_kernel; off a GPU it runs interpreted, slowly); "auto": "pallas" on a
    # GPU, else "scan" (benchmarks/RESULTS.md compares them). "stacked" is kept for the
    # comparison in benchmarks/env_throughput.py and benchmarks/render_throughput.py
    render_method: str = "auto"
    # what steps the physics (bricklax.sim.engine): "mjx", "native" (MuJoCo's C step through a
    # host callback, a hundred times MJX on a CPU) or "auto": native where jax's default backend
    # is the CPU, mjx on an accelerator
    engine: str = "auto"
    native_threads: int = 0  # the native engine's threads; 0: every core this process may use
    cameras: str = "static"  # CAMERAS: what the observation's image holds
    uncertainty: Uncertainty = Uncertainty()  # all zero: the exact cell (the paper's)

    def __post_init__(self):
        # each field's test and, for its error, what it allows
        checks = {
            "image_height": (self.image_height >= 8, ">= 8"),
            "image_width": (self.image_width >= 8, ">= 8"),
            "substeps": (self.substeps >= 1, ">= 1"),
            "physics_dt": (0.0 <= self.physics_dt <= 0.02, "0 (the MJCF's) to 0.02 s"),
            "solver_iterations": (self.solver_iterations >= 0, ">= 0 (0: the MJCF's)"),
            "integrator": _one_of(self.integrator, INTEGRATORS),
            "max_steps": (self.max_steps >= 1, ">= 1"),
            "settle_steps": (self.settle_steps >= 0, ">= 0"),
            "collision_depth": (self.collision_depth > 0, "> 0"),
            "rest_speed": (self.rest_speed > 0, "> 0"),
            "rest_rate": (self.rest_rate > 0, "> 0"),
            "success": _one_of(self.success, SUCCESS_RULES),
            "reward": _one_of(self.reward, reward.REWARDS),
            "curriculum_max_brick": (1 <= self.curriculum_max_brick <= cell.N_WALL_BRICKS,
                                     f"1 to {cell.N_WALL_BRICKS}"),
            "wall_contacts": _one_of(self.wall_contacts, WALL_CONTACT_MODES),
            "render_method": _one_of(self.render_method, RENDER_METHODS),
            "engine": _one_of(self.engine, engine.ENGINES),
            "native_threads": (self.native_threads >= 0, ">= 0 (0: every core)"),
            "cameras": _one_of(self.cameras, CAMERAS),
        }
        _raise_invalid(self, checks)
        if not self.physics.wall_pairs and self.settle_steps > 0:
            raise ValueError(
                "settle_steps > 0 needs wall_contacts='physics': with analytic wall contacts a "
                "released brick has nothing to rest on"
            )
        if self.uncertainty.grasp and self.physics.rigid_grasp:
            raise ValueError(
                "a grasp offset (uncertainty.grasp_*) needs the grasp weld: wall_contacts='rigid' "
                "makes the brick a fixed part of the gripper"
            )

    @property
    def physics(self) -> PhysicsMode:
        """The contact model `wall_contacts` names."""
        return PHYSICS_MODES[self.wall_contacts]

    @property
    def n_cameras(self) -> int:
        return 2 if self.cameras == "both" else 1

    @property
    def image_shape(self) -> tuple[int, int, int]:
        """The observation's image: (H, W, 4 per camera), RGB-D of each camera stacked."""
        return (self.image_height, self.image_width, 4 * self.n_cameras)
