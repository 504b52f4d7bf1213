"""Vision policy, SAC actor and twin critic (flax Linen, pure `apply` functions).

Architecture (the paper's, layer sizes stated once here):

    ImageEncoder   image uint8 (..., H, W, 4 per camera) RGB + depth -> x / 255
                   Conv 3x3 (`ENCODERS`): "cnn5" 32 s2, 32 s1, 64 s2, 64 s1, 64 s2; "cnn3" 32 s2,
                   64 s2, 64 s2 (SAME padding, ReLU each)
                   flatten -> Dense 128 -> LayerNorm -> tanh                  = 128-d feature
    state_features 17-d state -> 54: the state itself, sin and cos of the 6 joint angles in
                   radians and of the target's roll, pitch, yaw, and the tool features of
                   `kinematics.tool_features` (the tcp's pose from the joints and its error to
                   the target); fixed, no parameters
    PolicyNetwork  [feature 128, state features 54] -> Dense 256 ReLU -> Dense 256 ReLU
                   -> Dense 6 "mean"
                   unit = tanh(mean) in [-1, 1]^6, the joint *step* as a fraction of
                   ACTION_STEP, cubed; action = clip(joints + ACTION_STEP * unit^3, -1, 1),
                   the 6 normalized joint-angle targets the env takes (`unit_to_action`);
                   `unit=True` returns unit, `pre_tanh=True` the mean itself
    GaussianActor  "policy": a PolicyNetwork (identical parameter tree, so DAgger params drop in)
                   "log_std": Dense 6 on the policy's 256-d penultimate features,
                   kernel initialised to zero, bias to `init_log_std`; clipped to [-5, 2]
    QNetwork       own ImageEncoder -> [feature 128, state features 54, action 6]
                   -> Dense 256 ReLU -> Dense 256 ReLU -> Dense 1
    TwinQ          two QNetworks with separate parameters (nn.vmap, leading param axis 2),
                   output (..., 2)

At 64 x 64 the last conv map is 8 x 8 x 64, so the encoder's Dense 128 dominates the count
(see `count_params`). Images of any size >= 16 px work; the flatten size follows from H, W.
`dtype` sets the encoder's compute dtype (bfloat16 on GPU); parameters are always float32 and
every head computes in float32.

Why the output is a bounded step from the current joints: the env moves each joint toward its
target by at most the rated speed times the control step, so every target farther than that is
the same command as one at that distance. `ACTION_STEP` (1.25 x that distance, per joint) keeps
every distinct command reachable, and the network regresses a direction and speed in
[-1, 1] instead of reproducing the absolute joint angles (already in its input) to the
precision a placement needs; standing still, which is how a brick is placed, is unit = 0.

Why the step is the *cube* of the unit output (`STEP_POWER`): success needs the brick at rest
(below 0.02 m/s), i.e. joint steps under ~0.4% of ACTION_STEP for the base joints, and no
regressor is that exact around zero. The cube keeps full speed at |unit| = 1 and gives a 0.03
regression error near zero a step of 3e-5 of ACTION_STEP (benchmarks/RESULTS.md, "The joint
step is cubed", compares it with a linear step).

Why the state is expanded (`state_features`): the 17-d state gives the joints normalized over
their ranges, and joints 4 and 6 range over +-400 deg, so a 20 deg wrist error (enough to keep
a brick from aligning at the pre-place height) is a change of 0.05 in one input of range 2,
against the jump from "stand still" to "turn at full speed" in the label. sin and cos of the
angles in radians make that change 0.35; the raw state stays in (it tells the wrist's turns
apart, which sin and cos do not).

One factory builds them from a policy's spec (bricklax.learn.spec.PolicySpec: its tool
features, first convolution and privileged head): `policy_module(spec)`, `actor_module(spec)`,
`critic_module(spec)`; the classes' own defaults are the default spec's.

Parameter trees are the inner "params" dicts (no {"params": ...} wrapper), so
`actor_params["policy"] = policy_params` is the whole DAgger -> SAC hand-over
(`actor_from_policy` does it without mutating).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from bricklax.learn import conv
from bricklax.learn.spec import ENCODER_NAMES, PolicySpec
from bricklax.sim import contract, kinematics

Params = Mapping[str, Any]
Observation = Mapping[str, jax.Array]

STATE_DIM = contract.STATE_DIM
STATE_FEATURES = STATE_DIM + 2 * (6 + 3) + kinematics.TOOL_FEATURES  # `state_features`
ACTION_DIM = contract.ACTION_DIM
FEATURE_DIM = 128
LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0

CONTROL_DT = contract.CONTROL_DT
ACTION_STEP = contract.ACTION_STEP
STEP_POWER = 3  # joint step = ACTION_STEP * unit ** STEP_POWER (odd, so the sign is kept)
# below |unit| = STEP_KNEE the step is linear instead, with the same value at the knee
# (KNEE ** 3 = 0.1% of ACTION_STEP): the inverse (the labels) then has a slope of at most
# 1 / KNEE ** 2 = 100 rather than the cube root's unbounded one at zero, where it turned a float32
# rounding of 1e-7 in an at-rest expert's target into label noise of ~0.02
STEP_KNEE = 0.1

# the image encoders by name (PolicySpec.encoder): each convolution's (channels, stride), 3 x 3
# kernels. "cnn5" is the policy's first encoder; "cnn3" drops its two stride-1 layers, which held
# two thirds of its multiply-adds: a third of the cost of an update on a CPU
ENCODERS = {
    "cnn5": ((32, 2), (32, 1), (64, 2), (64, 1), (64, 2)),
    "cnn3": ((32, 2), (64, 2), (64, 2)),
}
assert tuple(ENCODERS) == ENCODER_NAMES
_MIN_IMAGE_SIZE = 16


def state_features(state: jax.Array, tool_features: bool = True) -> jax.Array:
    """(..., 17) state -> (..., STATE_FEATURES): the state, then sin and cos of the joint angles
    in radians (un-normalized from [-1, 1] over the joint ranges) and of the target's rpy, then
    the tool features (`kinematics.tool_features`); without them (`tool_features=False`, the
    ablation) the last TOOL_FEATURES columns are left out."""
    state = state.astype(jnp.float32)
    q = contract.denormalize_joints(state[..., contract.JOINTS], clip=False)
    rpy = state[..., contract.TARGET_RPY]
    angles = jnp.concatenate([q, rpy], axis=-1)
    parts = [state, jnp.sin(angles), jnp.cos(angles)]
    if tool_features:
        parts.append(kinematics.tool_features(q, state[..., contract.TARGET_POS], rpy[..., 2]))
    return jnp.concatenate(parts, axis=-1)


class ImageEncoder(nn.Module):
    """CNN (`ENCODERS[encoder]`): RGB-D uint8 image (..., H, W, 4 per camera) -> (..., 128)
    float32 feature."""

    feature_dim: int = FEATURE_DIM
    dtype: Any = jnp.float32
    # how the first convolution runs (`conv.first_layer`): "plain" or "space_to_depth"; the
    # same parameters and, up to float rounding, the same features either way
    first_conv: str = "plain"
    encoder: str = "cnn5"  # its layers: ENCODERS[encoder]

    @nn.compact
    def __call__(self, image: jax.Array) -> jax.Array:
        height, width = image.shape[-3], image.shape[-2]
        if min(height, width) < _MIN_IMAGE_SIZE:
            raise ValueError(
                f"image is {height} x {width}: ImageEncoder needs at least "
                f"{_MIN_IMAGE_SIZE} x {_MIN_IMAGE_SIZE} pixels"
            )
        x = image.astype(self.dtype) / 255.0
        for layer, (channels, stride) in enumerate(ENCODERS[self.encoder]):
            x = nn.Conv(
                channels,
                (3, 3),
                strides=(stride, stride),
                padding="SAME",
                dtype=self.dtype,
                param_dtype=jnp.float32,
                conv_general_dilated=(conv.first_layer(self.first_conv) if layer == 0
                                      else conv.for_backend()),
            )(x)
            x = nn.relu(x)
        x = x.reshape(x.shape[:-3] + (-1,))
        x = nn.Dense(self.feature_dim, dtype=self.dtype, param_dtype=jnp.float32)(x)
        # LayerNorm + tanh in float32 keeps the feature bounded whatever the compute dtype.
        x = nn.LayerNorm(dtype=jnp.float32, param_dtype=jnp.float32)(x.astype(jnp.float32))
        return jnp.tanh(x)


class PolicyNetwork(nn.Module):
    """DAgger policy and SAC mean head: observation -> 6 actions tanh-bounded to [-1, 1]."""

    hidden: Sequence[int] = (256, 256)
    action_dim: int = ACTION_DIM
    dtype: Any = jnp.float32
    tool_features: bool = True  # the tool features in the input (`state_features`)
    first_conv: str = "plain"  # ImageEncoder.first_conv
    # > 0: a linear head on the image features that predicts this many privileged numbers
    # (what the state does not show: DaggerConfig.aux_weight), trained beside the action; the
    # policy's action never reads it, so a policy loads and acts without it
    aux_dim: int = 0
    encoder_name: str = "cnn5"  # ImageEncoder.encoder

    def setup(self):
        self.encoder = ImageEncoder(dtype=self.dtype, first_conv=self.first_conv,
                                    encoder=self.encoder_name)
        self.fc = [nn.Dense(width) for width in self.hidden]
        self.mean = nn.Dense(self.action_dim)
        if self.aux_dim:
            self.aux_head = nn.Dense(self.aux_dim)

    def trunk(self, obs: Observation) -> jax.Array:
        """Penultimate features (..., hidden[-1]) from image and state."""
        return self._trunk(self.encoder(obs["image"]), obs["state"])

    def _trunk(self, image_features: jax.Array, state: jax.Array) -> jax.Array:
        x = jnp.concatenate([image_features, state_features(state, self.tool_features)], axis=-1)
        for layer in self.fc:
            x = nn.relu(layer(x))
        return x

    def head(self, features: jax.Array) -> jax.Array:
        """Pre-tanh mean (..., action_dim) from penultimate features."""
        return self.mean(features)

    def unit_and_privileged(self, obs: Observation) -> tuple[jax.Array, jax.Array]:
        """(the unit step (..., action_dim), the privileged head's prediction (..., aux_dim)),
        the image encoded once: what the DAgger loss with an auxiliary term reads."""
        z = self.encoder(obs["image"])
        return jnp.tanh(self.head(self._trunk(z, obs["state"]))), self.aux_head(z)

    def __call__(self, obs: Observation, pre_tanh: bool = False, unit: bool = False) -> jax.Array:
        if self.aux_dim and self.is_initializing():  # create the head's parameters
            self.unit_and_privileged(obs)
        mean = self.head(self.trunk(obs))
        if pre_tanh:
            return mean
        return jnp.tanh(mean) if unit else unit_to_action(obs["state"], jnp.tanh(mean))


def step_of_unit(unit: jax.Array) -> jax.Array:
    """Joint step as a fraction of ACTION_STEP: unit ** STEP_POWER, linear below STEP_KNEE."""
    knee = STEP_KNEE ** (STEP_POWER - 1)
    return jnp.where(jnp.abs(unit) < STEP_KNEE, unit * knee, unit**STEP_POWER)


def unit_of_step(step: jax.Array) -> jax.Array:
    """The inverse of `step_of_unit` on [-1, 1]."""
    knee = STEP_KNEE**STEP_POWER
    root = jnp.sign(step) * jnp.abs(step) ** (1.0 / STEP_POWER)
    return jnp.where(jnp.abs(step) < knee, step / STEP_KNEE ** (STEP_POWER - 1), root)


def unit_to_action(state: jax.Array, unit: jax.Array) -> jax.Array:
    """Env action (normalized joint targets) of a unit output:
    clip(joints + ACTION_STEP * step_of_unit(unit), -1, 1)."""
    joints = state[..., :ACTION_DIM].astype(jnp.float32)
    return jnp.clip(joints + jnp.asarray(ACTION_STEP) * step_of_unit(unit), -1.0, 1.0)


def action_to_unit(state: jax.Array, action: jax.Array) -> jax.Array:
    """The unit output (in [-1, 1]) that commands `action` from the current joints (clipped: a
    target farther than ACTION_STEP is the same command as one at ACTION_STEP); the inverse of
    `unit_to_action`. Used for labels, not differentiated."""
    joints = state[..., :ACTION_DIM].astype(jnp.float32)
    step = jnp.clip((action - joints) / jnp.asarray(ACTION_STEP), -1.0, 1.0)
    return unit_of_step(step)


class GaussianActor(nn.Module):
    """SAC actor: a PolicyNetwork mean (pre-tanh) and a log-std head on its penultimate features.

    Returns (mean_pre_tanh, log_std), both (..., action_dim); log_std clipped to [-5, 2].
    """

    hidden: Sequence[int] = (256, 256)
    action_dim: int = ACTION_DIM
    dtype: Any = jnp.float32
    init_log_std: float = -1.0
    tool_features: bool = True  # PolicyNetwork.tool_features
    first_conv: str = "plain"  # PolicyNetwork.first_conv
    encoder_name: str = "cnn5"  # PolicyNetwork.encoder_name

    def setup(self):
        self.policy = PolicyNetwork(self.hidden, self.action_dim, self.dtype,
                                    tool_features=self.tool_features,
                                    first_conv=self.first_conv, encoder_name=self.encoder_name)
        # Zero kernel: at initialisation the std is the same everywhere (exp(init_log_std)).
        self.log_std = nn.Dense(
            self.action_dim,
            kernel_init=nn.initializers.zeros,
            bias_init=nn.initializers.constant(self.init_log_std),
        )

    def __call__(self, obs: Observation) -> tuple[jax.Array, jax.Array]:
        features = self.policy.trunk(obs)
        mean = self.policy.head(features)
        log_std = jnp.clip(self.log_std(features), LOG_STD_MIN, LOG_STD_MAX)
        return mean, log_std


class QNetwork(nn.Module):
    """Critic: own ImageEncoder, then [feature, state, action] -> scalar Q of shape (...)."""

    hidden: Sequence[int] = (256, 256)
    dtype: Any = jnp.float32
    first_conv: str = "plain"  # ImageEncoder.first_conv
    encoder_name: str = "cnn5"  # ImageEncoder.encoder

    @nn.compact
    def __call__(self, obs: Observation, action: jax.Array) -> jax.Array:
        x = jnp.concatenate(
            [
                ImageEncoder(dtype=self.dtype, first_conv=self.first_conv,
                             encoder=self.encoder_name, name="encoder")(obs["image"]),
                state_features(obs["state"]),
                action.astype(jnp.float32),
            ],
            axis=-1,
        )
        for i, width in enumerate(self.hidden):
            x = nn.relu(nn.Dense(width, name=f"fc_{i}")(x))
        return nn.Dense(1, name="q")(x)[..., 0]


class TwinQ(nn.Module):
    """Two QNetworks with separate parameters (leading param axis 2); returns (..., 2)."""

    hidden: Sequence[int] = (256, 256)
    dtype: Any = jnp.float32
    num_heads: int = 2
    first_conv: str = "plain"  # QNetwork.first_conv
    encoder_name: str = "cnn5"  # QNetwork.encoder_name

    @nn.compact
    def __call__(self, obs: Observation, action: jax.Array) -> jax.Array:
        ensemble = nn.vmap(
            QNetwork,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=-1,
            axis_size=self.num_heads,
        )
        return ensemble(self.hidden, self.dtype, self.first_conv, self.encoder_name,
                        name="heads")(obs, action)


# ----- the one factory: networks from a policy spec --------------------------------------------

DEFAULT_SPEC = PolicySpec()


def policy_module(spec: PolicySpec = DEFAULT_SPEC, dtype: Any = jnp.float32) -> PolicyNetwork:
    """The PolicyNetwork of `spec` (its tool features, encoder, first convolution and
    privileged head), computing its encoder in `dtype`."""
    return PolicyNetwork(dtype=dtype, tool_features=spec.tool_features,
                         first_conv=spec.first_conv, aux_dim=spec.aux_dim,
                         encoder_name=spec.encoder)


def actor_module(spec: PolicySpec = DEFAULT_SPEC, init_log_std: float = -1.0,
                 dtype: Any = jnp.float32) -> GaussianActor:
    """SAC's actor for the policy of `spec`: its mean head is `policy_module(spec)` without the
    privileged head (SAC does not train one), so the policy's parameters drop in."""
    return GaussianActor(dtype=dtype, init_log_std=init_log_std,
                         tool_features=spec.tool_features, first_conv=spec.first_conv,
                         encoder_name=spec.encoder)


def critic_module(spec: PolicySpec = DEFAULT_SPEC, dtype: Any = jnp.float32) -> TwinQ:
    """SAC's twin critic for the policy of `spec` (its own encoders, of the policy's kind and
    run as `spec` runs its first convolution; every critic takes the tool features)."""
    return TwinQ(dtype=dtype, first_conv=spec.first_conv, encoder_name=spec.encoder)


# ----- tanh-Gaussian policy distribution -------------------------------------------------------


def _log_one_minus_tanh_sq(u: jax.Array) -> jax.Array:
    """log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2u)), stable for large |u|."""
    return 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def tanh_gaussian_log_prob(u: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """log density of the action tanh(u), u ~ N(mean, exp(log_std)^2), summed over the last axis."""
    z = (u - mean) * jnp.exp(-log_std)
    normal = -0.5 * z**2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
    return jnp.sum(normal - _log_one_minus_tanh_sq(u), axis=-1)


def sample_tanh_gaussian(
    mean_pre_tanh: jax.Array, log_std: jax.Array, key: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Reparameterised sample: (action = tanh(mean + std * eps) in (-1, 1), log_prob (...))."""
    eps = jax.random.normal(key, mean_pre_tanh.shape, mean_pre_tanh.dtype)
    u = mean_pre_tanh + jnp.exp(log_std) * eps
    return jnp.tanh(u), tanh_gaussian_log_prob(u, mean_pre_tanh, log_std)


def deterministic_action(mean_pre_tanh: jax.Array) -> jax.Array:
    """The actor's deterministic unit step tanh(mean), PolicyNetwork's `unit=True` output
    (`unit_to_action` makes it an env action)."""
    return jnp.tanh(mean_pre_tanh)


# ----- init / apply conveniences ---------------------------------------------------------------


def dummy_observation(image_shape: Sequence[int], state_dim: int = STATE_DIM) -> dict:
    """Zero observation with one leading batch dim, for `init`."""
    return {
        "image": jnp.zeros((1, *image_shape), jnp.uint8),
        "state": jnp.zeros((1, state_dim), jnp.float32),
    }


def init_policy(
    key: jax.Array,
    image_shape: Sequence[int] = (64, 64, 4),
    state_dim: int = STATE_DIM,
    module: PolicyNetwork | None = None,
) -> Params:
    """Parameters of `module` (default `policy_module()`)."""
    module = module or policy_module()
    return module.init(key, dummy_observation(image_shape, state_dim))["params"]


def apply_policy(
    params: Params,
    obs: Observation,
    module: PolicyNetwork | None = None,
    pre_tanh: bool = False,
    unit: bool = False,
) -> jax.Array:
    """Env actions (..., 6) in [-1, 1]; `unit=True`: the unit steps; `pre_tanh`: the mean."""
    return (module or policy_module()).apply(
        {"params": params}, obs, pre_tanh=pre_tanh, unit=unit
    )


def init_actor(
    key: jax.Array,
    image_shape: Sequence[int] = (64, 64, 4),
    state_dim: int = STATE_DIM,
    module: GaussianActor | None = None,
    policy_params: Params | None = None,
) -> Params:
    """GaussianActor parameters {"policy": ..., "log_std": ...}; `policy_params` (DAgger) replace
    the freshly initialised mean head when given."""
    module = module or actor_module()
    params = module.init(key, dummy_observation(image_shape, state_dim))["params"]
    return params if policy_params is None else actor_from_policy(params, policy_params)


def actor_from_policy(actor_params: Params, policy_params: Params) -> dict:
    """New actor params whose mean head is `policy_params` (structure checked, log-std kept)."""
    expected = jax.tree.structure(actor_params["policy"])
    got = jax.tree.structure(policy_params)
    if expected != got:
        raise ValueError(
            "policy params do not match the actor's mean head: build both with the same "
            f"hidden sizes and action_dim (expected {expected}, got {got})"
        )
    return {**actor_params, "policy": policy_params}


def apply_actor(
    params: Params, obs: Observation, module: GaussianActor | None = None
) -> tuple[jax.Array, jax.Array]:
    """(mean_pre_tanh, log_std), each (..., 6)."""
    return (module or actor_module()).apply({"params": params}, obs)


def init_twin_q(
    key: jax.Array,
    image_shape: Sequence[int] = (64, 64, 4),
    state_dim: int = STATE_DIM,
    action_dim: int = ACTION_DIM,
    module: TwinQ | None = None,
) -> Params:
    """TwinQ parameters; every leaf has a leading axis of size 2 (one slice per head)."""
    module = module or critic_module()
    action = jnp.zeros((1, action_dim), jnp.float32)
    return module.init(key, dummy_observation(image_shape, state_dim), action)["params"]


def apply_twin_q(
    params: Params, obs: Observation, action: jax.Array, module: TwinQ | None = None
) -> jax.Array:
    """Q values (..., 2)."""
    return (module or critic_module()).apply({"params": params}, obs, action)


def count_params(params: Any) -> int:
    """Number of scalars in a parameter pytree (arrays or `jax.eval_shape` structs)."""
    return sum(math.prod(np.shape(leaf)) for leaf in jax.tree.leaves(params))
