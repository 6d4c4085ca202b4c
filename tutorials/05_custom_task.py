# %% [markdown]
# # 05 - Your own task map: the centre of mass of the planar arm
#
# Nothing in the pipeline needs forward kinematics. Any differentiable `f(q)` defines manifolds
# `f(q) = p*`; `FunctionTask` wraps a plain torch function and takes its Jacobian from
# `torch.func`. Here the task is the **centre of mass** of the three-link arm (uniform links,
# different masses): hold the centre of mass still and the arm still has a curve of configurations
# to move along. We sample it, fit the field, project random configurations onto it and check the
# answers against the task itself.

# %%
# %matplotlib inline
import os

import torch

from torch_manifold import viz

torch.manual_seed(0)
QUICK = os.environ.get("TM_TUTORIAL_QUICK") == "1"  # small settings for the test suite

# %%
from torch_manifold import FunctionTask, PlanarArm

lengths = torch.tensor([0.3, 0.25, 0.2], dtype=torch.float64)
masses = torch.tensor([2.0, 1.5, 1.0], dtype=torch.float64)

def centre_of_mass(q):
    """(3,) joint angles -> (2,) centre of mass of three uniform rods."""
    a = torch.cumsum(q, -1)
    ends = torch.cumsum(torch.stack((lengths * torch.cos(a), lengths * torch.sin(a)), -1), 0)
    starts = torch.cat((torch.zeros(1, 2, dtype=q.dtype), ends[:-1]), 0)
    return (masses[:, None] * (starts + ends) / 2).sum(0) / masses.sum()

task = FunctionTask(centre_of_mass, n=3, m=2)
target = torch.tensor([0.15, 0.12], dtype=torch.float64)
print(task, "  f(0) =", task(torch.zeros(3, dtype=torch.float64)).tolist())

# %% [markdown]
# Sampling and fitting are the same calls as for a robot:

# %%
from torch_manifold.gp import ManifoldGP
from torch_manifold.sampling import sample_manifold

samples = sample_manifold(task, target, step=0.3, seed=0, max_components=4)
gp = ManifoldGP.fit(samples)
print(f"{len(samples)} samples in {samples.elapsed * 1e3:.1f} ms, {samples.n_components} piece(s), "
      f"max |r| {float(samples.residual_norm.max()):.1e}")
grid = viz.field_grid(gp, (0, 1, 2), resolution=24 if QUICK else 72)
fig = viz.plot_manifold_fields(grid, threshold=0.98 if QUICK else 0.99, samples=samples)
fig

# %% [markdown]
# What the manifold means physically: the arm moves, its centre of mass (the dots) does not.

# %%
arm = PlanarArm(lengths)        # only used to draw the links
piece = samples.q[samples.component == 0]
ordered = piece[viz.order_along_curve(piece)][:: max(1, len(piece) // 10)]
fig = viz.plot_planar_arm(arm, ordered, title="centre of mass held at the red cross")
ax = fig.axes[0]
com = task(ordered).numpy()
ax.plot(com[:, 0], com[:, 1], "ko", markersize=3, label="centre of mass")
ax.plot(*target.numpy(), "rx", markersize=12, markeredgewidth=2)
ax.set_xlim(-0.3, 0.7)
ax.set_ylim(-0.35, 0.55)
fig

# %% [markdown]
# ## Projecting onto the custom manifold
#
# Start near the manifold, project with the field, polish with the task's own Gauss-Newton, and
# compare the distance the field predicted with the distance actually travelled.

# %%
from torch_manifold.projection import project

g = torch.Generator().manual_seed(0)
q0 = samples.q[torch.randint(len(samples), (200,), generator=g)]
q0 = q0 + 0.2 * torch.randn(200, 3, generator=g, dtype=torch.float64)
res = project(gp, q0, max_steps=5, task=task, target=target, refine=True)
moved = (res.q - q0).norm(dim=-1)
print(f"success {float(res.converged.double().mean()) * 100:.0f} %, max residual {float(res.residual_norm.max()):.1e}")
print(f"field distance at the start vs distance moved: "
      f"median {float(gp.distance(q0).median()):.3f} vs {float(moved.median()):.3f} rad")

# %% [markdown]
# ## Checks

# %%
assert float(samples.residual_norm.max()) < 1e-5
assert float(res.converged.double().mean()) > 0.9
assert float(res.residual_norm[res.converged].max()) < 1e-8
assert torch.allclose(task(res.q[res.converged]), target.expand(int(res.converged.sum()), 2), atol=1e-8)
