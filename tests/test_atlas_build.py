"""The atlas's values against independent checks: a planar arm (textbook kinematics) and a small Panda grid."""
import numpy as np
import pytest
import torch

pytest.importorskip("zarr")

from _atlas_cases import FAST, panda_criteria, planar_build, planar_positions, planar_tip  # noqa: E402

from torch_manifold import robots  # noqa: E402
from torch_manifold.atlas import LAYOUT, Grid, build_atlas, open_atlas, orientation_pattern  # noqa: E402


@pytest.fixture(scope="module")
def planar(tmp_path_factory):
    store = tmp_path_factory.mktemp("atlas") / "planar.zarr"
    return planar_build(store), store


def test_planar_reachability_against_forward_kinematics(planar):
    atlas, _ = planar
    positions, _ = planar_positions()
    task = robots.load("planar3")
    inside = np.linalg.norm(positions, axis=1) < float(task.link_lengths.sum())
    assert atlas.reachable[:, 0].tolist() == inside.tolist()  # FK tips reached, points beyond the reach not
    assert atlas.reachability().tolist() == inside.astype(float).tolist()
    # the proof: the stored configuration puts the tip at the position (textbook formula, not the library's)
    tip = planar_tip(task, atlas.q[inside, 0])
    assert np.abs(tip - positions[inside]).max() <= 1e-6
    assert np.nanmax(atlas.residual) <= 1e-6 and np.isnan(atlas.q[~inside]).all()
    # a planar 3-link arm's self-motion at an interior point is one closed loop of positive length
    assert (atlas.n_components[inside, 0] >= 1).all() and (atlas.n_components[~inside, 0] == 0).all()
    assert (atlas.component_length[inside, 0, 0] > 0.5).all()


def test_planar_criteria_spread_and_lookup(planar):
    atlas, _ = planar
    task = robots.load("planar3")
    value, q = atlas.best("manipulability")
    ok = atlas.reachable[:, 0]
    # the stored value is the criterion at the stored configuration, and that configuration is on the manifold
    from torch_manifold.redundancy import Manipulability
    recomputed = Manipulability(task)(torch.as_tensor(q[ok, 0])).numpy()
    np.testing.assert_allclose(recomputed, value[ok, 0], atol=1e-12)
    assert np.abs(planar_tip(task, q[ok, 0]) - atlas.positions[ok]).max() <= 1e-6
    # the best value beats the proof configuration's value
    assert (value[ok, 0] >= Manipulability(task)(torch.as_tensor(atlas.q[ok, 0])).numpy() - 1e-12).all()
    rec = atlas.lookup(atlas.positions[0] + 1e-3)
    assert rec.p == 0 and rec.reachable and 1 <= rec.spread.shape[0] <= 16
    np.testing.assert_array_equal(rec.spread[0], atlas.q[0, 0])  # the proof first
    assert np.abs(planar_tip(task, rec.spread) - atlas.positions[0]).max() <= 1e-5  # spread samples on M
    assert atlas.seeds(atlas.positions[0]).shape == rec.spread.shape
    assert atlas.reachable_at(np.array([[0.0, 0.3], [2.0, 0.0]])).tolist() == [True, False]
    with pytest.raises(ValueError, match="criterion 'nope'"):
        atlas.best("nope")


def test_store_readable_without_the_library(planar):
    import zarr
    _, store = planar
    g = zarr.open_group(store, mode="r")
    attrs = dict(g.attrs)
    assert attrs["format"] == "torch-manifold-atlas" and attrs["state"] == "ready" and attrs["layout"] == LAYOUT
    P = attrs["arguments"]["n_positions"]
    assert g["reachable"].shape == (P, 1) and g["spread"].shape == (P, 1, 16, 3) and g["done"][:].all()
    for name in ("positions", "reachable", "q", "component_length", "voxel/reachability", "done"):
        assert name.split("/")[-1] in LAYOUT  # every array is documented
    assert g["q"].chunks[0] == attrs["arguments"]["chunk"]


def test_panda_small_grid_fk_poses_reachable_far_ones_not(tmp_path):
    pk = pytest.importorskip("pytorch_kinematics")
    panda = robots.load("panda", kind="pose")
    rng = np.random.default_rng(1)
    lo, hi = panda.lower.numpy(), panda.upper.numpy()
    q = lo + (hi - lo) * rng.uniform(0.15, 0.85, (2, 7))
    pk_chain = pk.build_serial_chain_from_urdf(robots.urdf_path("panda").read_bytes(),
                                               "panda_link8").to(dtype=torch.float64)
    T = pk_chain.forward_kinematics(torch.as_tensor(q)).get_matrix().numpy()
    positions = np.concatenate([T[:, :3, 3], [[2.0, 0.0, 0.5]]])      # two FK poses and one beyond the reach
    orientations = T[:, :3, :3]
    atlas = build_atlas(panda, positions, orientations, tmp_path / "panda.zarr", criteria=panda_criteria(panda),
                        chunk=1, seed=0, settings=FAST)
    assert atlas.reachable[0, 0] and atlas.reachable[1, 1]            # the FK poses (diagonal) are reached
    assert not atlas.reachable[2].any()                               # 2 m away: not
    ok = atlas.reachable
    M = pk_chain.forward_kinematics(torch.as_tensor(atlas.q[ok])).get_matrix().numpy()
    p_idx, o_idx = np.nonzero(ok)
    assert np.abs(M[:, :3, 3] - positions[p_idx]).max() < 1e-5       # pk parses origins in float32
    assert np.abs(M[:, :3, :3] - orientations[o_idx]).max() < 1e-5
    assert ((atlas.q[ok] >= lo - 1e-9) & (atlas.q[ok] <= hi + 1e-9)).all()
    value, qm = atlas.best("margin")
    assert np.isfinite(value[ok]).all() and np.isnan(value[~ok]).all()
    assert (atlas.n_components[ok] >= 1).all()


def test_grid_and_orientation_pattern():
    g = Grid((0.0, 0.0, 0.0), (0.16, 0.08, 0.0), 0.08)
    assert g.shape == (3, 2, 1) and g.positions().shape == (6, 3)
    assert g.index_of(np.array([[0.15, 0.01, 0.3], [-1.0, 0.07, 0.0]])).tolist() == [4, 1]
    R = orientation_pattern(50)
    assert R.shape == (50, 3, 3)
    np.testing.assert_allclose(np.einsum("oji,ojk->oik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    assert len({tuple(np.round(r.reshape(-1), 9)) for r in R}) == 50  # 50 distinct rotations
    assert len({tuple(np.round(r[:, 2], 9)) for r in R}) == 30  # approach axes repeat (azimuth + pi), as in Reuleaux


@pytest.mark.parametrize("positions, orientations, match", [
    (np.array([[0.3, np.nan, 0.4]]), 4, "positions has non-finite"),
    (np.zeros((3, 2)), 4, r"positions must have shape \(P, 3\)"),
    (np.zeros((0, 3)), 4, r"positions must have shape"),
    (np.zeros((2, 3)), np.zeros((2, 3, 3)), "orientations rows"),
    (np.zeros((2, 3)), np.full((1, 3, 3), np.nan), "orientations has non-finite"),
    (np.zeros((2, 3)), np.eye(3)[None, :2], r"orientations must have shape \(O, 3, 3\)"),
    (np.zeros((2, 3)), 0, "count must be >= 1"),
    (np.zeros((2, 3)), None, "needs orientations"),
])
def test_bad_input_raises_manifold_error(tmp_path, positions, orientations, match):
    from torch_manifold.errors import ManifoldError
    panda = robots.load("panda", kind="pose")
    with pytest.raises(ManifoldError, match=match):
        build_atlas(panda, positions, orientations, tmp_path / "bad.zarr")
    assert not (tmp_path / "bad.zarr").exists()  # refused before anything is written


@pytest.mark.parametrize("kwargs, match", [
    (dict(chunk=0), "chunk must be"), (dict(engine="spark"), "engine must be one of"),
    (dict(workers=0), "workers must be"), (dict(settings={"stepp": 1}), "unknown names"),
    (dict(settings={"step": -1.0}), r"settings\['step'\]"),
])
def test_bad_options_raise_manifold_error(tmp_path, kwargs, match):
    from torch_manifold.errors import ManifoldError
    with pytest.raises(ManifoldError, match=match):
        build_atlas(robots.load("planar3"), np.zeros((1, 2)), None, tmp_path / "bad.zarr", **kwargs)
    with pytest.raises(ManifoldError, match="Grid resolution"):
        Grid((0, 0), (1, 1), 0.0)
    with pytest.raises(ManifoldError, match="no orientation"):
        build_atlas(robots.load("planar3"), np.zeros((1, 2)), 4, tmp_path / "bad.zarr")


def test_open_atlas_of_missing_store_raises(tmp_path):
    from torch_manifold.errors import ManifoldError
    with pytest.raises(ManifoldError, match="no atlas there|not a finished atlas"):
        open_atlas(tmp_path / "nothing.zarr")


def test_panda_batched_search_equals_one_pose_at_a_time():
    """The chunk's batched search (numba kernels on the Panda) gives every pose what it gets alone."""
    from torch_manifold.atlas.search import chunk_manifolds
    from torch_manifold.atlas.spec import make_settings
    panda = robots.load("panda", kind="pose")
    lo, hi = panda.lower.numpy(), panda.upper.numpy()
    q = lo + (hi - lo) * np.random.default_rng(2).uniform(0.2, 0.8, (3, 7))
    T = panda.chain(torch.as_tensor(q)).numpy()
    targets = panda.pose_target(torch.as_tensor(np.concatenate([T[:, :3, 3], [[0.9, 0.0, 0.9]]])),
                                torch.as_tensor(np.concatenate([T[:, :3, :3], T[:1, :3, :3]])))
    settings = make_settings(dict(n_guesses=8, n_component_guesses=8, max_components=3))
    seeds = [11, 12, 13, 14]
    batch = chunk_manifolds(panda, targets, seeds, settings)
    assert all(b is not None for b in batch[:3])
    for k in range(4):
        alone = chunk_manifolds(panda, targets[k:k + 1], seeds[k:k + 1], settings)[0]
        assert (alone is None) == (batch[k] is None)
        if alone is not None:
            assert torch.equal(alone.q, batch[k].q) and torch.equal(alone.component, batch[k].component)


def test_reach_bound_never_rules_out_a_reachable_pose():
    from torch_manifold.atlas.bound import reach_bound
    panda = robots.load("panda", kind="pose")
    bound = reach_bound(panda)
    assert bound is not None and reach_bound(robots.load("planar3")) is None
    assert reach_bound(robots.load("panda", kind="position")) is None
    lo, hi = panda.lower.numpy(), panda.upper.numpy()
    q = lo + (hi - lo) * np.random.default_rng(3).uniform(0, 1, (4000, 7))
    T = panda.chain(torch.as_tensor(q)).numpy()
    assert not bound.unreachable(T[:, :3, 3], T[:, :3, :3]).any()        # forward kinematics: all reachable
    far = T[:, :3, 3] + 2.0 * T[:, :3, 3] / np.linalg.norm(T[:, :3, 3], axis=1, keepdims=True)
    assert bound.unreachable(far, T[:, :3, :3]).all()                     # 2 m beyond: none
