"""The automatic allowed-collision matrix decides by the triangle meshes where the hulls collide (issue 27: "pairs in
collision on nearly all random configurations, by exact mesh distance").

On PR2's right arm the convex hulls of five link pairs overlap on every sample (a concave link's hull holds its
neighbour), so a matrix decided by the hulls disables them as ``Always``, and a real collision of those pairs is
never checked; their meshes are apart on most samples. The independent reference is test_collision_meshes.py's:
trimesh meshes of the URDF's files posed by the model's own kinematics, ray-test crossings, vertex-surface and
edge-edge distances and ray-parity containment (neither coal nor pinocchio).
"""
from __future__ import annotations

import json
import warnings

import pytest
import torch
from _third_party import robot

from torch_manifold.collision import CollisionModel
from torch_manifold.collision.acm import (
    AcmSettings,
    automatic_matrix,
    cache_dir,
    cache_key,
    compute_matrix,
    default_state,
    random_states,
)
from torch_manifold.collision.exact import MeshGeometry, exact_available
from torch_manifold.errors import ManifoldWarning

pytestmark = pytest.mark.skipif(not exact_available(), reason="needs pinocchio with coal")
pytest.importorskip("rtree")  # the reference's ray tests

COARSE = {"max_overshoot": 0.1, "max_spheres": 8}  # the matrix is decided exactly: the cover only prunes
MESHES = AcmSettings(samples=200, cache=False)
HULLS = AcmSettings(samples=200, cache=False, meshes=False)
APART = ("r_forearm_roll_link", "r_upper_arm_link")  # hulls always overlap, meshes about 1 cm apart
SOMETIMES = ("r_shoulder_pan_link", "r_upper_arm_roll_link")  # hulls always overlap, meshes meet on a few samples


def _bare(name: str, **kwargs) -> CollisionModel:
    """Every checkable pair (no SRDF, no matrix): what the matrix examines."""
    r = robot(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ManifoldWarning)
        return CollisionModel.from_urdf(r.urdf_path, end_link=r.end, base_link=r.base, srdf=None,
                                        **{**COARSE, **kwargs})


def _reference(model: CollisionModel):
    from test_collision_meshes import Reference  # the trimesh reference (module docstring)

    return Reference(model)


@pytest.fixture(scope="module")
def pr2():
    model = _bare("pr2")
    return model, compute_matrix(model, MESHES), compute_matrix(model, HULLS)


def _samples(model: CollisionModel, settings: AcmSettings) -> torch.Tensor:
    """The matrix's own configurations: the default state, then its seeded samples."""
    return torch.cat([default_state(model), random_states(model, settings.samples, settings.seed)])


def test_pr2_pairs_whose_hulls_always_overlap_but_meshes_part_stay_checked(pr2):
    model, by_meshes, by_hulls = pr2
    assert by_meshes.method == "coal hulls then meshes" and by_hulls.method == "coal hulls"
    q = _samples(model, MESHES)
    hull_d = MeshGeometry.from_model(model).self_distances(q, [APART, SOMETIMES])
    assert (hull_d <= 0).all()  # the hulls overlap on every sample and the default state
    for pair in (APART, SOMETIMES):
        assert by_hulls.reasons[pair] == "Always" and by_hulls.shares[pair] == 1.0
        assert pair not in by_meshes.reasons, by_meshes.report()
    ref = _reference(model)
    for row in range(1, 5):  # apart by the reference where the hulls overlap
        distance, contained = ref.pair(q[row], *APART)
        assert distance > 1e-3 and not contained, (row, distance)
    free = MeshGeometry.from_model(model).free_rows(q[1:], [[SOMETIMES]] * MESHES.samples, 0.0)[0]
    met = [row + 1 for row, f in enumerate(free) if not f]
    assert 0 < len(met) < (1 - MESHES.always) * MESHES.samples  # neither never nor always
    for row in met[:2]:  # the meshes' collisions are real: a real collision of a pair the hulls disabled
        distance, contained = ref.pair(q[row], *SOMETIMES)
        assert distance == 0.0 or contained, (row, distance)
    distance, contained = ref.pair(q[next(r for r, f in enumerate(free, 1) if f)], *SOMETIMES)
    assert distance > 0 and not contained


def test_pairs_in_collision_by_their_meshes_stay_disabled(pr2):
    model, by_meshes, by_hulls = pr2
    assert set(by_meshes.pairs()) <= set(by_hulls.pairs())  # in collision by the meshes is by the hulls
    pair = ("r_shoulder_pan_link", "r_upper_arm_link")  # in collision in the default state and on most samples
    assert by_meshes.reasons[pair] == "Default", by_meshes.report()
    q = _samples(model, MESHES)
    distance, contained = _reference(model).pair(q[0], *pair)
    assert distance == 0.0 or contained
    talos = _bare("talos")
    acm = compute_matrix(talos, AcmSettings(samples=100, cache=False))
    always = ("arm_left_5_link", "arm_left_7_link")
    assert acm.reasons[always] == "Always" and acm.shares[always] == 1.0, acm.report()
    tq = _samples(talos, AcmSettings(samples=100))
    ref = _reference(_bare("talos", links=list(always)))  # the reference knows meshes and boxes (Talos has cylinders)
    for row in range(1, 4):
        distance, contained = ref.pair(tq[row], *always)
        assert distance == 0.0 or contained, (row, distance)


def test_the_cache_key_holds_the_decision_mode_and_old_files_are_not_read(tmp_path, monkeypatch):
    from test_collision_acm import _toy

    monkeypatch.setenv("TORCH_MANIFOLD_CACHE", str(tmp_path / "cache"))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ManifoldWarning)  # every configuration collides without a matrix
        model = _toy(tmp_path, srdf=None)
    settings = AcmSettings(samples=50)
    meshes = cache_key(model, settings, "coal hulls then meshes")
    assert meshes != cache_key(model, AcmSettings(samples=50, meshes=False), "coal hulls")
    assert meshes != cache_key(model, settings, "coal hulls")
    first = automatic_matrix(model, settings)
    assert first.key == meshes and not first.cached and first.method == "coal hulls then meshes"
    path = cache_dir() / f"{meshes[:32]}.json"
    old = json.loads(path.read_text())
    old.update(version=1, method="coal hulls", reasons=[])  # a matrix an older release wrote under this name
    path.write_text(json.dumps(old))
    again = automatic_matrix(model, settings)
    assert not again.cached and again.reasons == first.reasons
    assert automatic_matrix(model, settings).cached  # the recomputed one was written back
