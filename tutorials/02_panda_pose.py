# %% [markdown]
# # 02 - The Panda and a full pose target
#
# The Franka Panda has 7 joints; fixing the flange's position *and* orientation (6 numbers) leaves
# one redundant degree of freedom, so again the solutions form curves, now in a 7-D joint space and
# cut into pieces by the joint limits. We sample them, compare the cost with the planar arm
# (Table II), view the field in three chosen joints with the other four maximised out (Fig. 7 a-c),
# and draw poses taken from the manifold (Fig. 6).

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
from torch_manifold.sampling import sample_manifold

panda = robots.load("panda", kind="pose")           # flange panda_link8, residual: position + rotation
target = torch.tensor([0.5, 0.0, 0.4, 0.0, 1.0, 0.0, 0.0], dtype=torch.float64)  # xyz, quaternion wxyz: pointing down
planar = robots.load("planar3")
rows = []
for name, task, tgt, kw in (("3 DoF arm", planar, torch.tensor([0.35, 0.25], dtype=torch.float64), {}),
                            ("7 DoF Panda", panda, target, dict(respect_limits=True, max_components=4))):
    s = sample_manifold(task, tgt, step=0.5, seed=0, **kw)
    t0 = time.perf_counter()
    g = ManifoldGP.fit(s)
    t_fit = time.perf_counter() - t0
    rows.append((name, f"{task.m}-D", task.n - task.m, len(s), s.elapsed * 1e3, t_fit * 1e3))
table(rows, ["robot", "task", "redundant DoF", "samples", "sampling [ms]", "GP fit [ms]"])
samples, gp = s, g

# %% [markdown]
# Within the joint limits the Panda's self-motion is not one closed loop: the walk stops at a
# limit in both directions, and random restarts find the other pieces (`component`).

# %%
joints = viz.pick_joints(samples.q)      # the three joints along which the manifold moves most
limits = [(float(panda.lower[j]), float(panda.upper[j])) for j in joints]
fig = viz.plot_samples(samples, joints=joints, limits=limits,
                       title=f"{len(samples)} samples, {samples.n_components} pieces")
fig

# %% [markdown]
# ## The 7-D field seen in three joints (Fig. 7 a-c)
#
# For each grid point of the three chosen joints the other four take a set of candidate values (the
# samples' own values plus random ones) and we keep the largest `phi`, the smallest distance.

# %%
grid = viz.field_grid(gp, joints, resolution=18 if QUICK else 40, limits=limits,
                      others=samples, n_random=16 if QUICK else 128, generator=torch.Generator().manual_seed(0))
fig = viz.plot_manifold_fields(grid, threshold=0.95, samples=samples)
fig

# %% [markdown]
# ## Poses from the manifold (Fig. 6)
#
# `manifold_solutions` projects random configurations with the field, keeps those that land on the
# manifold, polishes them to exact solutions and returns a well-spread subset. All of them put the
# flange at the same pose.

# %%
from torch_manifold.projection import manifold_solutions

sols = manifold_solutions(gp, 6, task=panda, target=target, generator=torch.Generator().manual_seed(0))
print(f"{sols.n_valid} of {sols.n_candidates} random starts reached the manifold; "
      f"max residual {float(sols.residual_norm.max()):.1e}")
fig = viz.plot_robot(panda, sols.q, target=target[:3], title="six solutions of one pose target")
fig

# %% [markdown]
# For an interactive look, the same poses as a trimesh scene: `scene.export("poses.glb")` writes
# a file any glTF viewer opens (or `scene.show()` in a desktop session).

# %%
scene = viz.robot_scene(panda, sols.q, target=target[:3])
print(scene)

# %% [markdown]
# ## Checks

# %%
res = panda.residual(sols.q, target).norm(dim=-1)
print("residual of the solutions:", res.max().item())
assert len(sols) >= 3 and float(res.max()) < 1e-8
assert float(samples.residual_norm.max()) < 1e-5
