# %% [markdown]
# # 03 - Projection and planning with the field
#
# Once fitted, the field answers "how far is the manifold and which way" in one kernel evaluation.
# This notebook uses it three ways on the Panda pose task: a one-step projection of random
# configurations, a path that follows the field to the manifold (the red lines of Fig. 7) and a
# short trajectory optimised with a manifold cost, checked by executing it on the robot.

# %%
# %matplotlib inline
import os
import time

import torch

from torch_manifold import robots, viz

torch.manual_seed(0)
QUICK = os.environ.get("TM_TUTORIAL_QUICK") == "1"  # small settings for the test suite

# %%
from torch_manifold.gp import ManifoldGP
from torch_manifold.projection import path_to_manifold, project, refine_to_task
from torch_manifold.sampling import sample_manifold

panda = robots.load("panda", kind="pose")
target = torch.tensor([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0], dtype=torch.float64)
samples = sample_manifold(panda, target, step=0.5, seed=0, respect_limits=True, max_components=4)
gp = ManifoldGP.fit(samples)
g = torch.Generator().manual_seed(0)
q0 = panda.lower + (panda.upper - panda.lower) * torch.rand(128 if QUICK else 1024, 7, generator=g, dtype=torch.float64)

# %% [markdown]
# ## One step
#
# The step moves along the field's gradient by the field's own distance estimate: no iteration, no
# Jacobian of the robot. Far from every sample the field is flat and the step cannot help; near the
# manifold one step lands close to it.

# %%
t0 = time.perf_counter()
one = project(gp, q0, max_steps=1)
elapsed = time.perf_counter() - t0
r_before = panda.residual(q0, target).norm(dim=-1)
r_after = panda.residual(one.q, target).norm(dim=-1)
print(f"{len(q0)} configurations projected in {elapsed * 1e3:.2f} ms")
print(f"median task error: {float(r_before.median()):.3f} -> {float(r_after.median()):.3f}")
from matplotlib.figure import Figure

fig = Figure(figsize=(6, 3.2), layout="constrained")
ax = fig.add_subplot()
bins = torch.logspace(-4, 0.5, 40).numpy()
ax.hist(r_before.numpy(), bins=bins, alpha=0.6, label="random q")
ax.hist(r_after.numpy(), bins=bins, alpha=0.6, label="after one step")
ax.set_xscale("log")
ax.set_xlabel("task error |r| (position m + rotation rad)")
ax.legend()
fig

# %% [markdown]
# Adding a few field steps and an exact Gauss-Newton polish (`refine=True`) turns these into
# solutions of the task:

# %%
full = project(gp, q0, max_steps=10, task=panda, target=target, refine=True)
print(f"success {float(full.converged.double().mean()) * 100:.1f} %, "
      f"max residual {float(full.residual_norm[full.converged].max()):.1e}")

# %% [markdown]
# ## A path to the manifold (Fig. 7)
#
# `path_to_manifold` follows the field with bounded joint-space steps: the waypoints form a
# joint-space motion from an arbitrary configuration onto the manifold.

# %%
start = q0[full.converged][:4]
paths = path_to_manifold(gp, start, step_size=0.1, max_steps=200)
print("steps per path:", paths.accepted_steps.tolist(),
      " final distance:", [f"{d:.1e}" for d in paths.distance.tolist()])
joints = viz.pick_joints(samples.q)
limits = [(float(panda.lower[j]), float(panda.upper[j])) for j in joints]
grid = viz.field_grid(gp, joints, resolution=16 if QUICK else 36, limits=limits, others=samples,
                      n_random=16 if QUICK else 32)
fig = viz.plot_distance_field(grid, paths=paths.as_list(), title="paths to the manifold (red)")
fig

# %%
path = paths.path(0)
fig = viz.plot_robot(panda, path[torch.linspace(0, len(path) - 1, 5).round().long()], target=target[:3],
                     title="the robot along the first path (purple -> yellow)")
fig

# %% [markdown]
# ## A trajectory optimised with a manifold cost
#
# `optimize_trajectory` treats the waypoints as parameters of a torch optimiser (LBFGS) and
# minimises the squared field distance of the last waypoint plus a smoothness term: a small
# trajectory-optimisation problem in which the manifold is just a differentiable cost. Far from all
# samples the field is flat (the distance saturates at its cap), so the starts here lie within a few
# length-scales of the manifold.

# %%
from torch_manifold.integrations import optimize_trajectory

# the cost has a useful gradient where the field is informative: start a few length-scales away
g = torch.Generator().manual_seed(2)
start = samples.q[torch.randint(len(samples), (2,), generator=g)]
start = start + 0.6 * torch.randn(2, 7, generator=g, dtype=torch.float64)
print("start field distance:", [f"{d:.2f}" for d in gp.distance(start).tolist()])
opt = optimize_trajectory(gp, start, horizon=8, manifold_weight=100.0, smoothness_weight=1.0,
                          iterations=10 if QUICK else 30)
print("terminal field distance:", [f"{d:.2e}" for d in opt.terminal_distance.tolist()])
final = refine_to_task(panda, target, opt.trajectory[:, -1])
print("task error after an exact polish of the last waypoint:", [f"{r:.1e}" for r in final.residual_norm.tolist()])
traj = torch.cat([start[:, None], opt.trajectory], 1)
fig = viz.plot_distance_field(grid, paths=traj, title="optimised trajectories (red)")
fig

# %% [markdown]
# ## Checks

# %%
assert float(r_after.median()) < 0.5 * float(r_before.median())     # one step helps
assert float(full.converged.double().mean()) > 0.5 and float(full.residual_norm[full.converged].max()) < 1e-8
assert bool((paths.distance < 1e-2).all())
assert float(opt.terminal_distance.max()) < 0.05 and float(final.residual_norm.max()) < 1e-8
