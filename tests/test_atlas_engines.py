"""The ray engine (a local cluster) gives the same store as the local engine; the HDF5 export; the CLI."""
import json

import numpy as np
import pytest

pytest.importorskip("zarr")

from _atlas_cases import assert_same_arrays, planar_build, read_arrays  # noqa: E402


@pytest.fixture(scope="module")
def local_store(tmp_path_factory):
    store = tmp_path_factory.mktemp("local") / "local.zarr"
    planar_build(store, chunk=4)
    return store


def test_ray_engine_equals_local(tmp_path, local_store):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        atlas = planar_build(tmp_path / "ray.zarr", chunk=4, engine="ray")
    finally:
        ray.shutdown()
    assert atlas.build_report["engine"] == "ray" and atlas.build_report["chunks_computed"] == 4
    assert_same_arrays(read_arrays(tmp_path / "ray.zarr"), read_arrays(local_store))


def test_hdf5_export_has_reuleaux_layout(tmp_path, local_store):
    h5py = pytest.importorskip("h5py")
    from torch_manifold.atlas import export_hdf5, open_atlas
    atlas = open_atlas(local_store)
    path = export_hdf5(atlas, tmp_path / "map.h5")
    with h5py.File(path, "r") as f:
        assert set(f.keys()) == {"Spheres", "Poses", "Atlas"}
        spheres = f["/Spheres/sphere_dataset"][:]
        poses = f["/Poses/poses_dataset"][:]
        assert f["/Spheres/sphere_dataset"].dtype == np.float64 and f["/Poses/poses_dataset"].dtype == np.float32
        assert f["/Spheres/sphere_dataset"].attrs["Resolution"].shape == (1,)
        q = f["/Atlas/q"][:]
        args = json.loads(f["/Atlas"].attrs["arguments"])
    reached = np.nan_to_num(atlas.reachability()) > 0
    assert spheres.shape == (int(reached.sum()), 4) and poses.shape == (int(atlas.reachable.sum()), 10)
    np.testing.assert_allclose(spheres[:, :2], atlas.positions[reached])          # planar: z = 0
    assert (spheres[:, 2] == 0).all() and (spheres[:, 3] == 100.0).all()           # index in percent
    np.testing.assert_allclose(poses[:, :3], spheres[:, :3], atol=1e-6)            # one orientation per voxel
    np.testing.assert_allclose(poses[:, 6:], np.tile([0, 0, 0, 1.0], (poses.shape[0], 1)))  # x, y, z, w
    assert q.shape == (poses.shape[0], 3) and args["seed"] == atlas.arguments["seed"]


def test_cli_build_info_show_export(tmp_path, capsys):
    from torch_manifold.atlas.cli import main
    store = str(tmp_path / "cli.zarr")
    args = ["atlas", "build", store, "--robot", "planar3", "--lower", "-0.8", "-0.8", "--upper", "0.8", "0.8",
            "--resolution", "0.4", "--criteria", "manipulability", "--chunk", "25", "--no-progress",
            "--set", "n_guesses=8", "--set", "max_components=2"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "positions: 25" in out and "poses/s" in out
    assert main(["atlas", "info", store]) == 0 and "chunks: 1/1 done" in capsys.readouterr().out
    from torch_manifold.atlas import open_atlas
    atlas = open_atlas(store)
    points = np.random.default_rng(0).uniform(-1.2, 1.2, (300, 2))
    assert [atlas.lookup(p).p for p in points] == atlas.nearest(points).tolist()  # the float fast path = arrays
    assert np.abs(atlas.positions[atlas.nearest(points)] - np.clip(points, -0.8, 0.8)).max() <= 0.2 + 1e-12
    assert main(["atlas", "show", store, "--out", str(tmp_path / "s.png"), "--criterion", "manipulability"]) == 0
    assert (tmp_path / "s.png").stat().st_size > 1000
    assert main(["atlas", "export", store, str(tmp_path / "m.h5")]) == 0 and (tmp_path / "m.h5").exists()
    assert main(args + ["--seed", "1"]) == 2                      # other arguments: one line, status 2
    err = capsys.readouterr().err
    assert "other arguments: seed" in err and len(err.strip().splitlines()) == 1
