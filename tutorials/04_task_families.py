# %% [markdown]
# # 04 - Task families: a line and a rectangle
#
# A single target gives a 1-D self-motion manifold. Let the target move along a line (a 1-D task
# family) and the manifolds of all targets together form a 2-D surface in joint space; let it sweep a
# rectangle and they form a 3-D volume. These are the paper's Section IV-D tasks (Figs. 8-9,
# Table III): the flange points down at `z = 0.3` while its position follows the line
# `y = 0.6, -0.5 <= x <= 0.5` or covers the rectangle `0.4 <= x <= 0.5, -0.4 <= y <= 0.4`.

# %%
# %matplotlib inline
import os
import time

import torch

from torch_manifold import robots, viz

torch.manual_seed(0)
QUICK = os.environ.get("TM_TUTORIAL_QUICK") == "1"  # small settings for the test suite


# %%
def table(rows, header):
    """Print rows (tuples) under a header as an aligned text table."""
    cells = [header] + [[f"{v:.3g}" if isinstance(v, float) else str(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for k, r in enumerate(cells):
        print("  ".join(c.rjust(w) for c, w in zip(r, widths)))
        if k == 0:
            print("  ".join("-" * w for w in widths))


# %%
from torch_manifold.gp import ManifoldGP
from torch_manifold.sampling import paper_line_targets, paper_rectangle_targets, sample_manifold

panda = robots.load("panda", kind="pose")
families = {
    "line": paper_line_targets(8 if QUICK else 30),
    "rectangle": paper_rectangle_targets(3, 5) if QUICK else paper_rectangle_targets(5, 17),
}
step = 0.3 if QUICK else 0.1
runs, rows = {}, []
for name, targets in families.items():
    s = sample_manifold(panda, targets, step=step, seed=0, respect_limits=True)
    t0 = time.perf_counter()
    gp = ManifoldGP.fit(s, method="auto")
    t_fit = time.perf_counter() - t0
    rmse = float(s.residual_norm.pow(2).mean().sqrt())
    runs[name] = (targets, s, gp)
    rows.append((name, len(targets), len(s), s.elapsed, t_fit, rmse))
table(rows, ["task", "targets", "samples", "sampling [s]", "GP fit [s]", "RMSE |r| [m]"])

# %% [markdown]
# ## The task definitions (Fig. 8)
#
# The targets in the workspace, with the robot at one solution for a few of them.

# %%
from matplotlib.figure import Figure

fig = Figure(figsize=(10, 4.8), layout="constrained")
for k, (name, (targets, s, _)) in enumerate(runs.items()):
    ax = fig.add_subplot(1, 2, k + 1, projection="3d")
    picks = torch.linspace(0, len(targets) - 1, 3).round().long()
    poses = torch.stack([s.q[s.task_index == int(i)][0] for i in picks])
    viz.plot_robot(panda, poses, ax=ax, frames=False, title=f"{name} task")
    p = targets[:, :3].numpy()
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], color="red", s=8, depthshade=False)
fig

# %% [markdown]
# ## The manifolds of the families (Fig. 9)
#
# All samples in three joints, coloured by where along the task they belong: for the line the
# target's x, for the rectangle its y. Colours overlap because a 7-D object is squashed into 3-D.

# %%
fig = Figure(figsize=(10, 4.6), layout="constrained")
for k, (name, axis) in enumerate((("line", 0), ("rectangle", 1))):
    targets, s, _ = runs[name]
    viz.plot_samples(s, joints=(0, 1, 3), color_by=targets[s.task_index, axis], size=4,
                     ax=fig.add_subplot(1, 2, k + 1, projection="3d"),
                     limits=[(float(panda.lower[j]), float(panda.upper[j])) for j in (0, 1, 3)],
                     color_label=f"target {'xy'[axis]} [m]", title=f"{name} task: manifolds of all targets")
fig

# %% [markdown]
# ## One field for the whole family
#
# The family's GP is high wherever *some* target of the family is met. Projecting a configuration
# onto it and polishing against the nearest target of the family gives an exact solution for that
# target: here for random configurations near the line's manifolds.

# %%
from torch_manifold.projection import project, refine_to_task

targets, s, gp = runs["line"]
g = torch.Generator().manual_seed(0)
idx = torch.randint(len(s), (64,), generator=g)
q0 = s.q[idx] + 0.15 * torch.randn(64, 7, generator=g, dtype=torch.float64)
proj = project(gp, q0, max_steps=5)
# the target each projected configuration is closest to: the nearest sample's task
nearest = torch.cdist(proj.q, s.q).argmin(-1)
polished = refine_to_task(panda, targets[s.task_index[nearest]], proj.q)
print(f"field distance after projection: median {float(proj.distance.median()):.1e}; "
      f"after polishing: max task error {float(polished.residual_norm.max()):.1e}")

# %% [markdown]
# ## Checks

# %%
for name, (targets, s, _) in runs.items():
    assert float(s.residual_norm.max()) < 1e-5, name
    assert set(s.task_index.tolist()) == set(range(len(targets))), name   # every target has samples
assert float(polished.converged.double().mean()) > 0.9
