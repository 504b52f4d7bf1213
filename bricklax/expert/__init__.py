"""The IK expert that labels brick placements: batched JAX (hot path) and a mink reference."""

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
