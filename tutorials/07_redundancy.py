# %% [markdown]
# # 07 - Redundancy resolution over the whole manifold
#
# Every configuration of `M(p*)` reaches the target. Which one to use? The usual answers pick by a
# criterion: the most manipulable, the farthest from the joint limits or from obstacles, the nearest to
# the current posture. Local tools (TRAC-IK's solve types, cost terms in a local solver) keep the best
# of random restarts; they cannot say that the answer is the best there is. `torch_manifold.redundancy`
# traces every component of the manifold, takes the local maxima of the criterion along each, refines
# them by gradient ascent on the manifold and returns the best, with the best of every component as the
# evidence.
#
# Here: the Panda holding its gripper pointing down, five criteria along the manifold against arc length,
# the arm poses each one chooses, and the peers on the same problems.

# %%
# %matplotlib inline
import os

import matplotlib.pyplot as plt
import torch

import torch_manifold as tm
from torch_manifold import viz
from torch_manifold.collision import CollisionModel, Sphere
from torch_manifold.redundancy import (
    Clearance,
    InverseCondition,
    JointLimitMargin,
    Manipulability,
    PostureDistance,
    optimize_on_manifold,
)

torch.manual_seed(0)
torch.set_num_threads(1)  # small batches: one thread is fastest (the benchmarks run so too)
QUICK = os.environ.get("TM_TUTORIAL_QUICK") == "1"  # small settings for the test suite

panda = tm.robots.load("panda", kind="pose")
down = torch.diag(torch.tensor([1.0, -1.0, -1.0]))
target = panda.pose_target(torch.tensor([0.5, 0.0, 0.4]), down)
ball = Sphere([0.3, 0.3, 0.6], 0.1)
model = CollisionModel.from_task(panda, obstacles=[ball])  # self-collision and one obstacle
ready = torch.tensor([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], dtype=torch.float64)

criteria = {
    "manipulability": Manipulability(panda),  # sqrt(det(J J^T)), Yoshikawa
    "inverse condition": InverseCondition(panda),  # sigma_min / sigma_max
    "joint-limit margin": JointLimitMargin(panda),  # nearest limit, each joint in its own range
    "clearance": Clearance(model),  # the collision model's signed distance (m)
    "posture distance": PostureDistance(ready),  # minus the joint distance to the ready posture
}

# %% [markdown]
# ## 1. One call per criterion
#
# `optimize_on_manifold` traces the manifold (every component the component search finds), evaluates the
# criterion at every sample, and refines the local maxima of each component: the criterion's gradient is
# projected onto the null space of the task Jacobian, a step is taken and the shared solver brings it back
# onto the manifold, inside the joint limits and, with `collision=`, free. The answer is exact
# (`residual`), and `component_value` holds the best of every component.

# %%
optima = {}
for name, criterion in criteria.items():
    opt = optimize_on_manifold(panda, target, criterion, collision=model)
    optima[name] = opt
    print(f"{name:>18}: value {float(opt.value):+.5f}, success {bool(opt.success)}, residual "
          f"{float(opt.residual):.1e}, per component {[round(float(v), 4) for v in opt.component_value]}, "
          f"{opt.elapsed * 1e3:.0f} ms")

# %% [markdown]
# ## 2. The criteria along the manifold
#
# A dense trace of the same manifold (the same collision model) shows each criterion against arc length
# along every component: the optimum (a star) is the top of its curve, and where a component carries a
# better local maximum than another, only the search over every component finds it. Grey stretches are
# in collision, where no answer may lie.

# %%
dense = tm.sample_manifold(panda, target, step=0.05 if QUICK else 0.02, max_components=8,
                           n_component_guesses=128, seed=1, collision=model)
fig, axes = plt.subplots(1, len(criteria), figsize=(4.0 * len(criteria), 3.2))
for ax, (name, criterion) in zip(axes, criteria.items()):
    values = criterion(dense.q)
    for c in range(dense.n_components):
        mine = dense.component == c
        q_c, v_c, free_c = dense.q[mine], values[mine], dense.free[mine]
        s = torch.cat((torch.zeros(1, dtype=q_c.dtype), torch.cumsum(torch.diff(q_c, dim=0).norm(dim=-1), 0)))
        ax.plot(s, torch.where(free_c, v_c, torch.nan), label=f"component {c}")
        ax.plot(s, torch.where(free_c, torch.nan, v_c), color="0.8")
        opt = optima[name]
        if bool(opt.success):
            near = (q_c - opt.q).norm(dim=-1)
            if float(near.min()) < 0.05:
                k = int(near.argmin())
                ax.plot(float(s[k]), float(opt.value), "k*", markersize=12)
    ax.set_title(name)
    ax.set_xlabel("arc length (rad)")
axes[0].legend(fontsize=7)
fig.tight_layout()
fig

# %% [markdown]
# ## 3. The arm poses each criterion chooses

# %%
chosen = torch.stack([optima[name].q for name in criteria])
fig = viz.plot_robot(panda, chosen, target=target, obstacles=[ball],
                     title="the optimum of each criterion (purple: manipulability ... yellow: posture)")
fig

# %% [markdown]
# ## 4. The peers
#
# `benchmarks/bench_redundancy.py` compares, on random gripper-down targets (a quarter with an obstacle):
# the truth (a dense trace, step 0.01, refined), random restarts of our own solver for a time budget
# (TRAC-IK's way, at our time and ten times it) and Drake's `InverseKinematics` with the criterion as a
# cost from K random seeds. Here the same methods on this one target, with a small budget: how far each is
# from the optimum (relative gap) and how long it took.

# %%
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

root = Path.cwd() if (Path.cwd() / "benchmarks").is_dir() else Path.cwd().parent
if not (root / "benchmarks").is_dir():
    root = Path(tm.__file__).resolve().parents[1]  # run from elsewhere: the checkout the package is installed from
sys.path.insert(0, str(root))
from benchmarks import bench_redundancy as bench  # noqa: E402

setup = bench.Bench()
setup.model.set_obstacles([ball])
rows = []
for name in list(criteria)[: 2 if QUICK else 5]:
    criterion = criteria[name] if name != "clearance" else Clearance(setup.model)
    ours = bench.ours(setup, target, criterion)
    truth = bench.truth(setup, target, criterion, dense)
    best = max(truth["value"], ours["value"])
    restarts = bench.restarts(setup, target, criterion, ours["seconds"], np.random.default_rng(0))
    rows.append((name, bench._gap(best, ours["value"]), ours["seconds"], bench._gap(best, restarts["value"]),
                 restarts["seconds"]))
print("| criterion | ours gap | ours ms | restarts gap (same time) | restarts ms |")
print("|---|---:|---:|---:|---:|")
for r in rows:
    print(f"| {r[0]} | {r[1]:.1e} | {r[2] * 1e3:.0f} | {r[3]:.1e} | {r[4] * 1e3:.0f} |")

# %% [markdown]
# ## Checks

# %%
for name, opt in optima.items():
    assert bool(opt.success), name
    assert float(opt.residual) <= 1e-6, name
    assert bool(((opt.q >= panda.lower) & (opt.q <= panda.upper)).all()), name
    assert bool(model.is_free(opt.q[None])[0]), name
    assert float(opt.value) >= float(criteria[name](dense.q[dense.free]).max()) - 1e-3 * abs(float(opt.value)), name
assert all(r[1] <= 1e-3 for r in rows)  # ours at the optimum on this target
