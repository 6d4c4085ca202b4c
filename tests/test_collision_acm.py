"""Self-collision without an SRDF (issue 27 item 1): SRDF discovery, the automatic allowed-collision matrix, warnings.

The reference is pinocchio's own URDF geometry (``buildModelFromUrdf`` / ``buildGeomFromUrdf`` of the file, with
the package folder, meshes as scipy's convex hulls of their vertices), placed by pinocchio's kinematics from the
chain's joint values mapped by joint name: none of the model's code (its frames, mesh resolution, MeshGeometry).
Third-party models are built with a coarse sphere cover (``COARSE``: the matrix is decided by exact geometry, the
cover only prunes) and few samples, to keep the module fast.
"""
from __future__ import annotations

import logging
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import torch
from _example_robot_data import robots_dir
from _third_party import robot

from torch_manifold.collision import CollisionModel, disabled_pairs
from torch_manifold.collision import exact as exact_module
from torch_manifold.collision.acm import CACHE_ENV, AcmSettings, cache_dir, default_state, random_states
from torch_manifold.collision.narrow import NarrowPhase
from torch_manifold.collision.srdf import find_srdf, name_closeness, pair_key
from torch_manifold.errors import ManifoldWarning

pin = pytest.importorskip("pinocchio")

COARSE = {"max_overshoot": 0.1, "max_spheres": 8}
FEW = AcmSettings(samples=200)


@pytest.fixture(scope="module", autouse=True)
def acm_cache(tmp_path_factory):
    """Every matrix of this module in a fresh cache folder."""
    with pytest.MonkeyPatch.context() as mp:
        folder = tmp_path_factory.mktemp("acm_cache")
        mp.setenv(CACHE_ENV, str(folder))
        yield folder


def _build(name: str, **kwargs) -> CollisionModel:
    r = robot(name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ManifoldWarning)
        return CollisionModel.from_urdf(r.urdf_path, end_link=r.end, base_link=r.base, **{**COARSE, **kwargs})


def _scipy_hull(points: np.ndarray):
    """coal ``Convex`` of scipy's convex hull of ``points (V, 3)`` (not coal's own hull builders)."""
    import coal
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    slot = {int(v): k for k, v in enumerate(hull.vertices)}
    vertices, triangles = coal.StdVec_Vec3s(), coal.StdVec_Triangle()
    for v in points[hull.vertices]:
        vertices.append(v)
    for a, b, c in hull.simplices:
        triangles.append(coal.Triangle(slot[int(a)], slot[int(b)], slot[int(c)]))
    return coal.Convex(vertices, triangles)


class Reference:
    """Signed link-pair distances by pinocchio's URDF geometry of the file (hulls), at the chain's ``q``."""

    def __init__(self, model: CollisionModel, urdf: Path) -> None:
        import coal

        self.model = model
        self.pm = pin.buildModelFromUrdf(str(urdf))
        self.gm = pin.buildGeomFromUrdf(self.pm, str(urdf), pin.COLLISION, package_dirs=[str(robots_dir().parents[1])])
        self.objects: dict[str, list[int]] = {}
        for k, go in enumerate(self.gm.geometryObjects):
            if isinstance(go.geometry, coal.BVHModelBase):
                go.geometry = _scipy_hull(np.asarray(go.geometry.vertices(), dtype=np.float64))
            self.objects.setdefault(self.pm.frames[go.parentFrame].name, []).append(k)
        spec = model.chain.spec
        assert np.allclose(spec.offset, 0) and np.allclose(spec.multiplier, 1)  # theta = q on these chains

    def _configuration(self, row: np.ndarray) -> np.ndarray:
        x = pin.neutral(self.pm)
        values = {**self.model.held_joints, **dict(zip(self.model.chain.joint_names, row.tolist()))}
        for name, v in values.items():
            if not self.pm.existJointName(name):
                continue
            j = self.pm.joints[self.pm.getJointId(name)]
            if j.nq == 2:
                x[j.idx_q:j.idx_q + 2] = np.cos(v), np.sin(v)
            elif j.nq == 1:
                x[j.idx_q] = v
        return x

    def distances(self, q: torch.Tensor, pairs: list[tuple[str, str]]) -> np.ndarray:
        """``(B, P)`` min signed distance over the two links' geometry objects."""
        self.gm.removeAllCollisionPairs()
        index = []
        for a, b in pairs:
            ks = []
            for i in self.objects[a]:
                for j in self.objects[b]:
                    ks.append(len(self.gm.collisionPairs))
                    self.gm.addCollisionPair(pin.CollisionPair(i, j))
            index.append(ks)
        gd = pin.GeometryData(self.gm)
        data = self.pm.createData()
        out = np.empty((q.shape[0], len(pairs)))
        for b, row in enumerate(q.double().numpy()):
            pin.forwardKinematics(self.pm, data, self._configuration(row))
            pin.updateGeometryPlacements(self.pm, data, self.gm, gd)
            for p, ks in enumerate(index):
                out[b, p] = min(pin.computeDistance(self.gm, gd, k).min_distance for k in ks)
        return out


# ------------------------------------------------------------------------------------------- discovery
def _links(urdf: Path) -> list[str]:
    return [el.get("name", "") for el in ET.parse(urdf).getroot().findall("link")]


@pytest.mark.parametrize("name", ["baxter", "talos", "ur5", "pr2", "xarm7", "tiago", "kinova"])
def test_discovery_picks_the_file_the_package_ships(name):
    r = robot(name)
    choice = find_srdf(r.urdf_path, _links(r.urdf_path))
    if name == "kinova":  # kinova.srdf disables nothing: no use for self-collision
        assert choice.path is None and "kinova.srdf: disables no pair" in choice.reason
    else:
        assert choice.path == r.srdf_path, choice.reason
    if choice.path is not None:
        assert choice.path.name in choice.reason and "robot name" in choice.reason


def _srdf(robot_name: str, pairs) -> str:
    rows = "".join(f'<disable_collisions link1="{a}" link2="{b}" reason="Adjacent"/>' for a, b in pairs)
    return f'<robot name="{robot_name}">{rows}</robot>'


def test_discovery_ranks_robot_name_links_and_file_name(tmp_path):
    urdf_dir, srdf_dir = tmp_path / "pkg" / "urdf", tmp_path / "pkg" / "srdf"
    urdf_dir.mkdir(parents=True)
    srdf_dir.mkdir()
    urdf = urdf_dir / "arm_robot.urdf"
    urdf.write_text('<robot name="arm"><link name="a"/><link name="b"/><link name="c"/><link name="hand"/></robot>')
    (srdf_dir / "arm_gripper.srdf").write_text(_srdf("arm", [("a", "b"), ("b", "c"), ("c", "hand")]))
    (srdf_dir / "arm.srdf").write_text(_srdf("arm", [("a", "b")]))
    (srdf_dir / "arm_robot_other.srdf").write_text(_srdf("other", [("a", "b"), ("b", "c")]))
    (srdf_dir / "broken.srdf").write_text("<robot name='arm'><disable_collisions")
    (srdf_dir / "foreign.srdf").write_text(_srdf("arm", [("a", "x"), ("b", "c")]))
    choice = find_srdf(urdf, ["a", "b", "c"])
    assert choice.path == srdf_dir / "arm.srdf", choice.reason  # not the one carrying most pairs
    rejected = {c.path.name: c.rejected for c in choice.candidates if c.rejected}
    assert set(rejected) == {"broken.srdf"} and "malformed" in rejected["broken.srdf"]
    assert name_closeness("ur5_robot", "ur5") > name_closeness("ur5_robot", "ur5_joint_limited_robot")
    assert name_closeness("ur5_robot", "ur5") > name_closeness("ur5_robot", "ur5_gripper")
    (srdf_dir / "arm.srdf").unlink()
    (srdf_dir / "arm_gripper.srdf").unlink()
    assert find_srdf(urdf, ["a", "b", "c"]).path == srdf_dir / "foreign.srdf"  # a link the URDF lacks ranks last
    assert find_srdf(urdf, ["hand"]).path is None  # nothing disables a pair of these links


def test_the_model_says_which_srdf_it_took_and_the_srdf_modes(caplog):
    r = robot("ur5")
    with caplog.at_level(logging.INFO, logger="torch_manifold.collision.model"):
        auto = _build("ur5")
    assert auto.srdf == r.srdf_path and auto.srdf_choice is not None and auto.srdf_choice.path == r.srdf_path
    assert auto.acm is None and "ur5.srdf" in caplog.text
    computed = _build("ur5", srdf="acm", acm=FEW)
    assert computed.srdf is None and computed.acm is not None and computed.acm.pairs_checked > 0
    bare = _build("ur5", srdf=None)
    assert bare.acm is None and bare.srdf is None and set(auto.self_pairs) < set(bare.self_pairs)
    a, b = auto.self_pairs[0]
    reversed_pair = _build("ur5", srdf=_srdf("ur5", [(b, a)]))  # one pair, in reverse order
    assert (a, b) not in reversed_pair.self_pairs and len(reversed_pair.self_pairs) == len(bare.self_pairs) - 1


# ------------------------------------------------------------------------------------------- the matrix
@pytest.fixture(scope="module")
def tiago():
    model = _build("tiago", acm=FEW)  # ships no SRDF
    return model, Reference(model, robot("tiago").urdf_path)


def test_tiago_without_srdf_takes_the_matrix_and_has_free_configurations(tiago):
    model, ref = tiago
    assert model.srdf is None and model.srdf_choice is not None and model.srdf_choice.path is None
    assert model.acm is not None and model.acm.method == "coal hulls then meshes" and model.acm.counts()["Adjacent"] > 0
    q = random_states(model, 24, seed=7)
    free = model.is_free(q)
    assert int(free.sum()) >= 4, model.explain(q[:3])
    d = ref.distances(q[free], model.self_pairs)  # what the model calls free is free by the reference
    assert (d > 0).all(), d.min()


@pytest.mark.parametrize("name", ["baxter", "pr2", "talos"])
def test_matrix_against_the_shipped_srdf_and_the_reference(name):
    model = _build(name, srdf="acm", acm=FEW)
    acm = model.acm
    shipped = {pair_key(a, b) for a, b, _ in disabled_pairs(robot(name).srdf_path)}
    found = acm.pairs("Default") + acm.pairs("Always")
    assert found and all(p in shipped for p in found), (found, acm.report())
    ref = Reference(model, robot(name).urdf_path)
    q = random_states(model, 60, seed=11)  # fresh samples
    share = (ref.distances(q, found) <= 0).mean(0)
    assert (share >= 0.5).all(), dict(zip(found, share))  # no pair disabled that is free on most of them
    if name == "pr2":  # by the hulls alone: the reference's decision on every pair and the matrix's own samples
        hulls = _build(name, srdf="acm", acm=AcmSettings(samples=FEW.samples, meshes=False)).acm
        assert set(found) <= set(hulls.pairs("Default") + hulls.pairs("Always"))  # the meshes only keep more
        found = hulls.pairs("Default") + hulls.pairs("Always")
        examined = sorted(set(found) | {pair_key(a, b) for a, b in model.self_pairs})
        hit = ref.distances(torch.cat([default_state(model), random_states(model, FEW.samples, FEW.seed)]),
                            examined) <= 0
        rate = hit[1:].mean(0)
        expect = {p for p, h0, r in zip(examined, hit[0], rate) if r >= FEW.always or (h0 and r >= FEW.default_share)}
        assert set(found) == expect, (set(found) ^ expect, acm.report())


@pytest.mark.parametrize("name", ["baxter", "talos", "ur5"])
def test_no_srdf_passed_finds_the_shipped_one_and_has_free_configurations(name):
    model = _build(name)
    assert model.srdf == robot(name).srdf_path and model.acm is None
    q = random_states(model, 16, seed=5)
    by_meshes = model.is_free(q)  # the default narrow phase: the triangle meshes where the hulls overlap
    model.narrow_phase = NarrowPhase(meshes=False)  # the hulls alone, the reference's shapes here
    free = model.is_free(q)
    assert free.any(), model.explain(q[:3])
    assert not (free & ~by_meshes).any()  # the meshes only free more (held against meshes in test_collision_meshes)
    d = Reference(model, robot(name).urdf_path).distances(q[free], model.self_pairs)
    assert (d > 0).all(), d.min()  # what the model calls free is free by the reference


def test_tiago_matrix_misses_no_pair_the_reference_finds_always_in_collision(tiago):
    model, ref = tiago
    q = random_states(model, 30, seed=3)
    share = (ref.distances(q, model.self_pairs) <= 0).mean(0)
    assert share.max() < 0.9, [p for p, s in zip(model.self_pairs, share) if s >= 0.9]


def test_srdf_export_round_trips(tiago, tmp_path):
    model, _ = tiago
    path = model.acm.save(tmp_path / "tiago.srdf")
    root = ET.parse(path).getroot()
    assert root.tag == "robot" and root.get("name") == "tiago"
    assert {(a, b, r) for a, b, r in disabled_pairs(path)} == set(model.acm.disabled())
    again = _build("tiago", srdf=path)
    assert again.acm is None and again.self_pairs == model.self_pairs


def test_the_cache_is_hit_on_a_second_build_and_keyed_by_the_settings(acm_cache, caplog):
    first = _build("ur5", srdf="acm", acm=AcmSettings(samples=50, seed=1))
    assert not first.acm.cached and cache_dir() == acm_cache / "acm"
    assert (acm_cache / "acm" / f"{first.acm.key[:32]}.json").is_file()
    second = _build("ur5", srdf="acm", acm=AcmSettings(samples=50, seed=1))
    assert second.acm.cached and second.acm.reasons == first.acm.reasons and second.acm.key == first.acm.key
    other = _build("ur5", srdf="acm", acm=AcmSettings(samples=50, seed=2))
    assert not other.acm.cached and other.acm.key != first.acm.key
    (acm_cache / "acm" / f"{first.acm.key[:32]}.json").write_text("{not json")
    with caplog.at_level(logging.WARNING, logger="torch_manifold.collision.acm"):
        third = _build("ur5", srdf="acm", acm=AcmSettings(samples=50, seed=1))
    assert not third.acm.cached and third.acm.reasons == first.acm.reasons and "unreadable" in caplog.text


# ------------------------------------------------------------------------------------------- a toy robot
TOY = """<robot name="toy">
  <link name="base"><collision><geometry><box size="0.4 0.4 0.2"/></geometry></collision></link>
  <link name="post"><collision><origin xyz="0.45 0 0.3"/>
    <geometry><box size="0.1 0.1 0.2"/></geometry></collision></link>
  <joint name="fix" type="fixed"><parent link="base"/><child link="post"/></joint>
  <link name="wall"><collision><origin xyz="-0.25 0 0.32"/>
    <geometry><box size="0.5 0.9 0.04"/></geometry></collision></link>
  <joint name="fix2" type="fixed"><parent link="base"/><child link="wall"/></joint>
  <link name="l1"><collision><origin xyz="0 0 0.05"/>
    <geometry><cylinder radius="0.04" length="0.1"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="l2"><collision><origin xyz="0 0 -0.05"/><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="l3"><collision><origin xyz="0.3 0 0"/><geometry><box size="0.3 0.04 0.04"/></geometry></collision></link>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
</robot>"""
"""base and l2 overlap by construction (Always); l3 hits the post near q = 0 only (in collision in the default
state, free on most samples: kept); l3 sweeps through the wall on about half the samples (kept); l2 never meets the
post."""


def _toy(tmp_path: Path, **kwargs) -> CollisionModel:
    path = tmp_path / "toy.urdf"
    path.write_text(TOY)
    return CollisionModel.from_urdf(path, end_link="l3", **kwargs)


def test_toy_matrix_reasons_default_guard_and_never(tmp_path):
    model = _toy(tmp_path, acm=AcmSettings(samples=200))
    acm = model.acm
    assert acm.reasons[("base", "l2")] == "Always" and acm.shares[("base", "l2")] == 1.0
    assert ("l3", "post") not in acm.reasons and any("l3 - post" in n for n in acm.notes)
    assert ("l3", "post") in {pair_key(a, b) for a, b in model.self_pairs}
    assert model.excluded_pairs[("base", "l2")] == "acm Always" and "Always   base - l2" in acm.report()
    assert ("l3", "wall") in {pair_key(a, b) for a, b in model.self_pairs}  # in collision on about half the samples
    loose = _toy(tmp_path, acm=AcmSettings(samples=200, default_share=0.0)).acm
    assert loose.reasons[pair_key("l3", "post")] == "Default"  # MoveIt's rule
    never = _toy(tmp_path, acm=AcmSettings(samples=200, never=True)).acm
    assert never.reasons[pair_key("l2", "post")] == "Never" and pair_key("l3", "post") not in never.reasons


def test_toy_matrix_does_not_depend_on_the_cover(tmp_path):
    settings = AcmSettings(samples=300, cache=False)
    tight = _toy(tmp_path, acm=settings).acm
    coarse = _toy(tmp_path, acm=settings, max_overshoot=0.2, max_spheres=2).acm
    assert tight.reasons == coarse.reasons and tight.shares == coarse.shares


def test_toy_without_pinocchio_falls_back_to_the_spheres_and_says_so(tmp_path, monkeypatch):
    monkeypatch.setattr(exact_module, "exact_available", lambda: False)
    with pytest.warns(ManifoldWarning, match="sphere cover alone"):
        model = _toy(tmp_path, acm=AcmSettings(samples=100), narrow_phase=False)
    assert model.acm.method == "spheres" and model.acm.reasons[("base", "l2")] == "Always"


def test_warnings_name_the_pairs_and_the_knobs(tmp_path):
    with pytest.warns(ManifoldWarning, match=r"every configuration .* base - l2 .*allowed_collisions="):
        _toy(tmp_path, srdf=None)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ManifoldWarning)
        _toy(tmp_path)  # the matrix frees it: no warning
    with pytest.warns(ManifoldWarning, match=r"max_overshoot=0.01 m on 1 link\(s\): l1 0.017 m.*max_spheres="):
        _toy(tmp_path, max_overshoot=0.01, max_spheres=2, links=["l1"])  # the cylinder needs more than two spheres


def test_cli_writes_the_matrix_as_an_srdf_and_refuses_in_one_line(tmp_path, capsys):
    from torch_manifold import cli

    (tmp_path / "toy.urdf").write_text(TOY)
    out = tmp_path / "toy.srdf"
    assert cli.main(["acm", str(tmp_path / "toy.urdf"), "--end", "l3", "--out", str(out), "--samples", "100"]) == 0
    printed = capsys.readouterr().out
    assert "Always   base - l2" in printed and str(out) in printed
    assert ("base", "l2", "Always") in disabled_pairs(out)
    assert cli.main(["acm", str(tmp_path / "toy.urdf"), "--end", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown end_link 'nope'" in err
    assert cli.main(["acm", str(tmp_path / "toy.urdf"), "--end", "l3", "--always", "2"]) == 2
    assert "always" in capsys.readouterr().err
