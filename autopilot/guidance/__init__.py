"""Guidance: smooth references (ξ_r, v_r, v̇_r, v̈_r) for the controller, for the modes and,
through autopilot.mission.plan, for missions; all inside one Envelope."""

from autopilot.guidance.envelope import Envelope, Fence
from autopilot.guidance.path import DepthProfile, HorizontalPath, PathReference, SpeedProfile
from autopilot.guidance.planner import PathBuilder, PlanError, guided_to, guided_velocity, loiter_at, surface_from

__all__ = ["DepthProfile", "Envelope", "Fence", "HorizontalPath", "PathBuilder", "PathReference", "PlanError", "SpeedProfile",
           "guided_to", "guided_velocity", "loiter_at", "surface_from"]
