"""The IK expert that labels brick placements: batched JAX (`core`, the hot path), the mink
expert it is checked against (`mink`), and the scripted pick from the pile (`pick`)."""

from bricklax.expert.core import (
    APPROACH,
    DESCEND,
    BatchedExpert,
    ExpertConfig,
    ExpertPlan,
    ReachabilityCheck,
    TcpIK,
    design_reachable,
    expert_action,
    expert_plan,
    make_expert_policy,
    tool_down_quat,
    waypoints,
)

__all__ = [
    "APPROACH",
    "DESCEND",
    "BatchedExpert",
    "ExpertConfig",
    "ExpertPlan",
    "ReachabilityCheck",
    "TcpIK",
    "design_reachable",
    "expert_action",
    "expert_plan",
    "make_expert_policy",
    "tool_down_quat",
    "waypoints",
]
