# %% [markdown]
# # 06 - Planning on the manifold around obstacles
#
# The manifold `M(p*) = {q : f(q) = p*}` is what a planner needs when the task must hold while the
# robot moves. `torch_manifold.planning` has three planners on top of the sampler, the solver and the
# field, each returning a `ManifoldPlan` (path, success, reason, residual, clearance, timings):
#
# 1. `plan_self_motion`: the gripper keeps its pose while the elbow swings around an obstacle;
# 2. `plan_task_path`: the gripper follows a line pointing down, the redundancy chosen to stay free;
# 3. `plan_to_manifold`: from an arbitrary configuration onto the manifold, around the obstacle.
#
# Every plan is checked here by code other than the planner's: the task's own residual and the
# collision model at a finer resolution (and Drake's exact geometry in the comparison at the end).

# %%
# %matplotlib inline
import os
import tempfile

import torch

import torch_manifold as tm
from torch_manifold import viz
from torch_manifold.collision import CollisionModel, Sphere

torch.manual_seed(0)
QUICK = os.environ.get("TM_TUTORIAL_QUICK") == "1"  # small settings for the test suite

panda = tm.robots.load("panda", kind="pose")
down = torch.diag(torch.tensor([1.0, -1.0, -1.0]))
target = panda.pose_target(torch.tensor([0.5, 0.0, 0.4]), down)
ball = Sphere([0.3, 0.3, 0.6], 0.1)
model = CollisionModel.from_task(panda, obstacles=[ball])  # the Panda as spheres, with self-collision
print(model)


def dense(path, per=10):
    """Points every 1/per of each straight segment of a path (our own check, finer than the planner's)."""
    u = torch.linspace(0, 1, per + 1, dtype=path.dtype)[:-1]
    return (path[:-1, None] + u[None, :, None] * torch.diff(path, dim=0)[:, None]).reshape(-1, path.shape[1])


# %% [markdown]
# ## 1. Self-motion: hold the pose, swing the elbow
#
# The collision-aware sampler already splits the manifold into free arcs: the obstacle blocks a
# stretch of it. Start and goal half a free arc apart (its rows are in path order, but on a closed
# loop they may wrap round its first sample, where the first and last row are neighbours): the
# planner traces the manifold from the start, routes through the free samples and densifies the
# route by Newton projection, so every waypoint is on the manifold and consecutive ones are at most
# 0.05 rad apart.

# %%
from torch_manifold.planning import plan_self_motion

samples = tm.sample_manifold(panda, target, step=0.1, seed=0, collision=model)
print(f"{len(samples)} samples, free arcs per target {samples.settings['free_components_per_target'].tolist()}, "
      f"blocked stretches {samples.settings['blocked']}")
arc = samples.q[samples.free_component == 1]
q_a, q_b = arc[len(arc) // 4], arc[3 * len(arc) // 4]  # half the arc apart, whether or not its rows wrap
self_plan = plan_self_motion(panda, target, q_a, q_b, collision=model)
print(self_plan)
print({k: f"{v * 1e3:.1f} ms" for k, v in self_plan.timings.items()})
r_self = panda.residual(self_plan.path, target).norm(dim=-1)
c_self = model(dense(self_plan.path))
print(f"checked here: max residual {float(r_self.max()):.1e}, min clearance {float(c_self.min()):.3f} m, "
      f"largest step {float(torch.diff(self_plan.path, dim=0).norm(dim=-1).max()):.3f} rad")

# %%
pick = torch.linspace(0, len(self_plan) - 1, 6).round().long()
fig = viz.plot_robot(panda, self_plan.path[pick], target=target, obstacles=[ball],
                     title="self-motion: the flange pose held, the elbow swings (purple -> yellow)")
fig

# %% [markdown]
# Across the blocked stretch there is no free route, and the planner says so instead of returning
# a path through the obstacle:

# %%
other = samples.q[samples.free_component == 0][0]
blocked = plan_self_motion(panda, target, q_a, other, collision=model)
print(blocked.success, "-", blocked.reason)

# %% [markdown]
# ## 2. A task path: the gripper along a line, pointing down
#
# `plan_task_path` samples the manifold of every pose of the line in one batched call, picks one
# free sample per pose by dynamic programming (shortest joint motion), smooths the choice while each
# waypoint stays on its own manifold, and fills the gaps with waypoints on the manifolds of the
# interpolated poses.

# %%
from torch_manifold.planning import plan_task_path
from torch_manifold.sampling import paper_line_targets

line = paper_line_targets(10 if QUICK else 30)
wall = Sphere([0.0, 0.3, 0.7], 0.1)
line_model = CollisionModel.from_task(panda, obstacles=[wall])
first = tm.sample_manifold(panda, line[0], step=0.1, seed=0)
start = first.q[len(first) // 2]
line_plan = plan_task_path(panda, line, start, collision=line_model)
print(line_plan)
r_line = panda.residual(line_plan.path, line_plan.targets).norm(dim=-1)
c_line = line_model(dense(line_plan.path))
print(f"checked here: max residual {float(r_line.max()):.1e}, min clearance {float(c_line.min()):.3f} m")
pick = torch.linspace(0, len(line_plan) - 1, 6).round().long()
fig = viz.plot_robot(panda, line_plan.path[pick], target=line[len(line) // 2], obstacles=[wall],
                     title="task path: the gripper on the line (purple -> yellow)")
fig

# %% [markdown]
# ## 3. Reach the manifold from anywhere
#
# With a field fitted on the free samples, `plan_to_manifold` optimises a short trajectory (the
# field's distance at the end, a collision hinge through the model's smooth minimum, smoothness and
# joint limits; Levenberg-Marquardt by default, `method="optim"` for torch.optim's LBFGS or
# `method="mppi"`), then polishes the last waypoint onto the exact manifold and checks the path.

# %%
from torch_manifold.planning import plan_to_manifold

field = tm.ManifoldGP.fit(samples.free_samples())
g = torch.Generator().manual_seed(1)
while True:
    q_far = panda.lower + (panda.upper - panda.lower) * torch.rand(7, generator=g, dtype=torch.float64)
    if bool(model.is_free(q_far[None], 0.02)):
        break
reach_plan = plan_to_manifold(field, q_far, collision=model, task=panda, target=target)
print(reach_plan)
r_reach = panda.residual(reach_plan.path[-1:], target).norm()
c_reach = model(dense(reach_plan.path))
print(f"checked here: end residual {float(r_reach):.1e}, min clearance {float(c_reach.min()):.3f} m")
pick = torch.linspace(0, len(reach_plan) - 1, 6).round().long()
fig = viz.plot_robot(panda, reach_plan.path[pick], target=target, obstacles=[ball],
                     title="onto the manifold from a random start (purple -> yellow)")
fig

# %% [markdown]
# ## The self-motion as a 3-D scene
#
# `viz.robot_scene` puts poses along the plan into one trimesh scene with the obstacle; saved as
# GLB it opens in any web viewer (e.g. https://gltf-viewer.donmccurdy.com).

# %%
scene = viz.robot_scene(panda, self_plan.path[torch.linspace(0, len(self_plan) - 1, 12).round().long()],
                        target=target, obstacles=[ball])
glb = os.path.join(tempfile.gettempdir(), "06_self_motion.glb")
scene.export(glb)
print(f"{len(scene.geometry)} meshes -> {glb} ({os.path.getsize(glb) / 1e3:.0f} kB)")

# %% [markdown]
# ## Against Drake on the same three problems
#
# The peer (`benchmarks/planning_peer.py`): Drake's `KinematicTrajectoryOptimization` with the pose
# held by position and orientation constraints and `MinimumDistanceLowerBoundConstraint` against the
# same obstacles and URDF, solved by SNOPT; Drake's exact geometry measures both planners' clearance.
# One problem each here (one run each, so the times are indicative only); `python
# benchmarks/bench_planning.py` runs the randomised benchmark.

# %%
import sys
from pathlib import Path

root = Path.cwd() if (Path.cwd() / "benchmarks").is_dir() else Path.cwd().parent
if not (root / "benchmarks").is_dir():
    root = Path(tm.__file__).resolve().parents[1]
sys.path.insert(0, str(root))
rows = []
try:
    import pydrake  # noqa: F401

    from benchmarks import planning_peer as peer
    from benchmarks.collision_reference import build_scene, reference_distance
except ImportError as err:
    peer = None
    print("Drake not available:", err)
if peer is not None:
    problems = [
        ("self-motion", model, self_plan,
         lambda: plan_self_motion(panda, target, q_a, q_b, collision=model),
         lambda sc: peer.drake_self_motion(sc, target.numpy(), q_a.numpy(), q_b.numpy())),
        ("task path", line_model, line_plan, lambda: plan_task_path(panda, line, start, collision=line_model),
         lambda sc: peer.drake_task_path(sc, line.numpy(), start.numpy())),
        ("to manifold", model, reach_plan,
         lambda: plan_to_manifold(field, q_far, collision=model, task=panda, target=target),
         lambda sc: peer.drake_to_manifold(sc, target.numpy(), q_far.numpy())),
    ]
    for name, m, ours, again, solve in problems:
        exact = build_scene(m)
        ours = again()  # timed again: the first call of each planner above includes one-off warm-up
        theirs = solve(peer.build_planning_scene(m))
        ours_clear = float(reference_distance(exact, dense(ours.path, 4).numpy()).min())
        theirs_clear = float(reference_distance(exact, theirs.path).min())
        rows.append((name, ours.success, ours.timings["total"], ours_clear, theirs.success, theirs.seconds,
                     theirs_clear, theirs.status))
    print("| problem | ours ok | ours s | ours clearance (Drake) | Drake ok | Drake s | Drake clearance | SNOPT |")
    print("|---|---|---:|---:|---|---:|---:|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.3f} | {r[3]:.4f} | {r[4]} | {r[5]:.3f} | {r[6]:.4f} | {r[7]} |")

# %% [markdown]
# ## Checks

# %%
assert self_plan.success and float(r_self.max()) <= 1e-6 and float(c_self.min()) > 0
assert float(torch.diff(self_plan.path, dim=0).norm(dim=-1).max()) <= 0.05 + 1e-12
assert not blocked.success and "no free route" in blocked.reason
assert line_plan.success and float(r_line.max()) <= 1e-6 and float(c_line.min()) > 0
assert reach_plan.success and float(r_reach) <= 1e-6 and float(c_reach.min()) > 0
assert all(bool(((p.path >= panda.lower) & (p.path <= panda.upper)).all()) for p in (self_plan, line_plan, reach_plan))
assert all(r[3] > 0 for r in rows)  # ours: no contact by Drake's exact geometry
