"""Small, seeded atlas cases shared by the atlas tests (and by the subprocess a resume test kills)."""
import numpy as np

from torch_manifold import robots
from torch_manifold.redundancy import JointLimitMargin, Manipulability

FAST = dict(n_guesses=8, n_component_guesses=8, max_components=2, max_steps=200, step=0.5)
"""Per-pose settings small enough for the tests (a few ms a pose on the planar arm)."""


def planar_positions(n_inside=12, n_outside=4, seed=0):
    """Tips of random planar-arm configurations (reachable by construction) and points beyond its reach."""
    task = robots.load("planar3")
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (n_inside, 3))
    inside = planar_tip(task, q)
    angle = rng.uniform(-np.pi, np.pi, n_outside)
    radius = float(task.link_lengths.sum()) + rng.uniform(0.05, 0.3, n_outside)
    outside = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    return np.concatenate([inside, outside]), q


def planar_tip(task, q):
    """Tip position by the textbook formula (independent of the library's kinematics): ``(B, 3) -> (B, 2)``."""
    lengths = task.link_lengths.numpy()
    phi = np.cumsum(q, axis=1)
    return np.stack([(lengths * np.cos(phi)).sum(1), (lengths * np.sin(phi)).sum(1)], axis=1)


def planar_build(store, chunk=2, workers=None, engine="local", seed=3, settings=None, positions=None):
    """The planar arm atlas the resume and engine tests build (with the manipulability criterion)."""
    from torch_manifold.atlas import build_atlas
    task = robots.load("planar3")
    pos = planar_positions()[0] if positions is None else positions
    return build_atlas(task, pos, None, store, criteria=[Manipulability(task)], chunk=chunk, workers=workers,
                       engine=engine, seed=seed, settings=dict(FAST, **(settings or {})))


def panda_criteria(task):
    return {"manipulability": Manipulability(task), "margin": JointLimitMargin(task)}


ARRAYS = ("positions", "orientations", "targets", "reachable", "residual", "q", "n_components", "component_length",
          "n_samples", "n_spread", "spread", "criteria/manipulability/value", "criteria/manipulability/q",
          "criteria/manipulability/voxel_mean", "criteria/manipulability/voxel_max", "voxel/reachability",
          "voxel/components_mean", "voxel/length_mean", "done")


def read_arrays(store):
    """Every array of a planar atlas store, read with zarr alone."""
    import zarr
    g = zarr.open_group(store, mode="r")
    return {name: np.asarray(g[name][:]) for name in ARRAYS}


def assert_same_arrays(a, b):
    assert a.keys() == b.keys()
    for name in a:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
