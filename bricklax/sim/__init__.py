"""The simulated cell, from a wall design to a batched, rendered MJX world.

`cell` (robot, gripper, brick and camera numbers), `model` (the MJCF and every name code refers
to), `designs/` (the design space: the five parameters, the brick targets, sampling, the splits,
files and pictures), `env` (reset/step over a State pytree, a brax Env), `env_config` (its
settings), `batch` (the env over a batch of worlds), `engine` (what steps the physics), `sensor`
(the env's cameras as one object: rays, scenes, the static layer, the image), `cameras` (the
camera models: rays, jitter, noise), `render` / `render_kernel` (the RGB-D proxy), `world` (a
world's reset data, an episode's world), `as_built` (the wall as built), `grasp` (the grasp
offset), `contact`, `reward` (the paper's reward and the success tests), `held_brick` (the
command that holds it, its pose, rest and collisions after a step), `episode` (the env's
per-episode bookkeeping), `contract` (what a policy sees and does), `kinematics` (forward
kinematics of the arm), `rotations`, `rollout` (a policy driving every world) and `video`
(frames for people).
Nothing here imports from the learners or the evaluation.
"""
