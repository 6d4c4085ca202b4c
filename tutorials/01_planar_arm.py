# %% [markdown]
# # 01 - The planar 3-link arm: sampling a manifold and the fields it induces
#
# A three-link planar arm has three joint angles but its tip position has only two coordinates, so
# every reachable tip target is met by a whole **curve** of configurations: its self-motion
# manifold. This notebook samples that curve three ways (the paper's Table I and Fig. 3), fits the
# GP implicit surface to the samples and draws the field, its level set and the distance field it
# induces (Fig. 4), and finishes with the 2-D manifold of an x-only task (Fig. 5).

# %%
# %matplotlib inline
import math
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
task = robots.load("planar3")          # link lengths 0.3, 0.25, 0.2 m; all joints wrap at +-pi
target = torch.tensor([0.35, 0.25], dtype=torch.float64)
print(task, "target", target.tolist())

# %% [markdown]
# ## Three ways to sample the manifold (Table I)
#
# *Newton* walks along the null space of the Jacobian with step `beta` and projects back onto the
# manifold after every step; *zigzag* overshoots the manifold on purpose and stops correcting as soon
# as the correction direction flips; *random IK* solves the task from random seeds. The coverage volume counts grid
# points near the samples (spacing 0.05); the residual says how far the samples are from the task.

# %%
from torch_manifold.sampling import coverage_volume, random_ik_samples, sample_manifold

steps = (1.5, 1.0, 0.5, 0.1)
counts = (15, 30, 150) if QUICK else (15, 30, 150, 300)
runs, rows = {}, []
for method in ("newton", "zigzag"):
    for beta in steps:
        s = sample_manifold(task, target, method=method, step=beta, seed=0)
        runs[method, beta] = s
        rows.append((method, beta, s.elapsed * 1e3, coverage_volume(s, eps=0.05),
                     float(s.residual_norm.mean()), len(s)))
for n in counts:
    s = random_ik_samples(task, target, n, seed=0)
    runs["random", n] = s
    rows.append(("random IK", "-", s.elapsed * 1e3, coverage_volume(s, eps=0.05),
                 float(s.residual_norm.mean()), len(s)))
table(rows, ["method", "beta", "time [ms]", "coverage V", "mean |r| [m]", "N"])

# %% [markdown]
# Small steps give more samples, more coverage and more time. Zigzag's samples sit further from the
# manifold (it never converges on purpose); random IK pays a full solve per sample and leaves gaps.
# (The paper's coverage numbers are reproduced with a neighbourhood of 0.05, see `coverage_volume`.)
#
# ## The samples in joint space (Fig. 3)

# %%
fig = viz.plot_sampling_comparison(
    [{"Newton": runs["newton", 0.1], "Zigzag": runs["zigzag", 0.1], "Random IK": runs["random", 150]},
     {"Newton": runs["newton", 1.0], "Zigzag": runs["zigzag", 1.0], "Random IK": runs["random", 15]}],
    titles=["beta = 0.1 vs 150 random IK", "beta = 1.0 vs 15 random IK"])
fig

# %% [markdown]
# The same manifold seen in the workspace: every configuration puts the tip on the target, the
# colour runs along the curve.

# %%
fine = runs["newton", 0.1]
ordered = fine.q[viz.order_along_curve(fine.q)]
fig = viz.plot_planar_arm(task, ordered[:: max(1, len(ordered) // 14)], target=target,
                          title="self-motion of the planar arm")
fig

# %% [markdown]
# ## The GP implicit surface and its fields (Fig. 4)
#
# The GP is fitted with value 1 at every Newton sample (`beta = 0.5`, as in the paper). Its mean
# `phi(q)` is close to 1 on the manifold and decays away from it; grid points with `phi > 0.995`
# reconstruct the curve, and inverting the kernel turns `phi` into a distance `d(q)`.

# %%
from torch_manifold.gp import ManifoldGP

samples = runs["newton", 0.5]
t0 = time.perf_counter()
gp = ManifoldGP.fit(samples)
t_fit = time.perf_counter() - t0
print(f"{len(samples)} samples, GP fitted in {t_fit * 1e3:.2f} ms, lengthscale {gp.lengthscale:.3f}")
resolution = 32 if QUICK else 96          # the paper uses a 0.05 rad grid (126 points per axis)
threshold = 0.98 if QUICK else 0.995
grid = viz.field_grid(gp, (0, 1, 2), resolution=resolution)
fig = viz.plot_manifold_fields(grid, threshold=threshold, samples=samples)
fig

# %% [markdown]
# ### How good is the distance?
#
# Ground truth: a dense Newton sampling (`beta = 0.01`) and the wrapped Euclidean distance to its
# nearest point. We compare at random configurations within 0.3 rad of the manifold, where the
# kernel inversion is meant to be accurate.

# %%
dense = sample_manifold(task, target, step=0.02 if QUICK else 0.01, seed=0)
g = torch.Generator().manual_seed(1)
q = (torch.rand(4000 if QUICK else 20000, 3, generator=g, dtype=torch.float64) * 2 - 1) * math.pi
diff = torch.remainder(q[:, None] - dense.q[None] + math.pi, 2 * math.pi) - math.pi
d_true = diff.norm(dim=-1).min(-1).values
near = d_true < 0.3
rmse = float((gp.distance(q[near]) - d_true[near]).pow(2).mean().sqrt())
print(f"{int(near.sum())} test points, distance RMSE {rmse:.4f} rad (paper: 7.67e-3)")

# %% [markdown]
# ## A 2-D manifold: the x-only task (Fig. 5)
#
# Asking only for the tip's x coordinate (`x = 0.05`) leaves two redundant degrees of freedom: the
# solution set is a surface in joint space. The sampler grows a frontier over the 2-D null space.

# %%
task_x = robots.load("planar3", components=("x",))
surface = sample_manifold(task_x, torch.tensor([0.05], dtype=torch.float64), step=0.8 if QUICK else 0.3, seed=0)
gp_x = ManifoldGP.fit(surface)
print(f"{len(surface)} samples in {surface.elapsed:.2f} s, max |r| {float(surface.residual_norm.max()):.1e}")
from matplotlib.figure import Figure

fig = Figure(figsize=(10, 4.4), layout="constrained")
viz.plot_samples(surface, color_by=surface.q[:, 0], color_label="$q_1$", size=3,
                 ax=fig.add_subplot(1, 2, 1, projection="3d"), title="2-D null-space manifold (colour: q1)")
viz.plot_distance_field(gp_x, (0, 1, 2), resolution=24 if QUICK else 40, ax=fig.add_subplot(1, 2, 2, projection="3d"),
                        title="distance field")
fig

# %% [markdown]
# ## Checks

# %%
assert float(runs["newton", 0.5].residual_norm.max()) < 1e-5      # Newton samples solve the task
inside = grid.points[grid.phi.reshape(-1) > threshold]
err = (task(inside) - target).norm(dim=-1)
print(f"level-set points: {len(inside)}, task error mean {float(err.mean()):.3f} m")
assert len(inside) > 10 and float(err.mean()) < 0.05                  # the level set is the manifold
assert rmse < 0.1                                                       # the distance is locally right
assert float(surface.residual_norm.max()) < 1e-5
