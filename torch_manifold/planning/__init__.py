"""Planning on solution manifolds around obstacles.

* :func:`plan_self_motion`: move inside one manifold ``f(q) = p*`` (the task value held all the way);
* :func:`plan_task_path`: follow a task-space path given as a family of targets, choosing the redundancy;
* :func:`plan_to_manifold`: reach a manifold from an arbitrary start (trajectory optimisation on a field);

each returns a :class:`ManifoldPlan`, whose ``path`` is continuous (periodic joints unwrapped along it, every step
the short way round, from a wrapped start) and whose ``wrapped_path`` is the same rows wrapped to ``[-pi, pi)``. A
start or goal the planner must move onto the manifold by more than ``max_endpoint_move`` is a failure saying so; a
failure's ``reason`` names the option that would help where one would. A collision checker is a callable
``q (B, n) -> (B,)`` (signed distance in metres, e.g. a :class:`~torch_manifold.collision.CollisionModel`, or
bools), see :mod:`.collision`.
"""
from .collision import Clearance, check_segments
from .plan import ManifoldPlan
from .self_motion import plan_self_motion
from .task_path import plan_task_path
from .to_manifold import ReachCost, plan_to_manifold

__all__ = ["ManifoldPlan", "plan_self_motion", "plan_task_path", "plan_to_manifold", "ReachCost", "Clearance",
           "check_segments"]
