"""learn/: the layered procedural source, a tiny end-to-end training run that lowers its loss,
torch's forward pass against scenes.network's numpy one, determinism, the weights and
manifest written atomically through the CLI, the CLI's refusals, and the manifest check (no
evaluated scene's volume among the shipped network's training volumes)."""

import json
import sys

import numpy as np
import pytest
from cli_run import one_line_exit_2, run

import scenes
from learn import dataset, families
from learn import run as learn_run
from learn import train as train_mod
from scenes import field
from scenes import network as netmod
from scenes.sources import Procedural, read

torch = pytest.importorskip("torch")

TINY = dict(points=200, spp=16)
DRAWS = [("cloud", 10_000, 16), ("layered", 10_004, 16), ("blob", 10_003, 16)]


def test_layered_source_shape_determinism_and_bands():
    opts = {"resolution": [20, 16, 12], "seed": 5, "layers": 4}
    a = read("procedural:layered", opts)
    assert a.shape == (12, 16, 20) and a.dtype == np.float32
    assert np.array_equal(a, read("procedural:layered", opts))
    assert not np.array_equal(a, read("procedural:layered", {**opts, "seed": 6}))
    values = np.unique(a)
    assert values[0] == 0.0 and 2 <= len(values) <= 5  # piecewise constant: ≤ layers + air
    assert a[0, 0, 0] == 0.0 and a[6, 8, 10] > 0  # corner clear, centre solid
    slabs = read("procedural:layered", {**opts, "kind": "slabs", "noise": 0.0})
    assert np.array_equal(slabs[:, 0], slabs[:, -1])  # symmetric in y (|y| bands)
    scene = scenes.load("sphere-thin").with_({"volume": {"source": "procedural:layered"}})
    assert scene.values.shape == (64, 64, 64)


def test_casting_source_has_thin_walls_dense_inserts_and_bores():
    from scipy.ndimage import distance_transform_edt

    opts = {"resolution": 48, "seed": 3, "parts": 2, "wall": 0.1, "inserts": 0, "bores": 0}
    a = read("procedural:casting", opts)
    assert a.shape == (48, 48, 48) and a.dtype == np.float32
    assert np.array_equal(a, read("procedural:casting", opts))
    assert not np.array_equal(a, read("procedural:casting", {**opts, "seed": 4}))
    walls = (a >= 0.4) & (a <= 0.75)
    assert walls.any() and a[0, 0, 0] == 0.0 and np.unique(a).size <= 3  # air, wall, filling
    # thin: no wall voxel is farther than the wall's thickness (0.1 half-extents = 2.4
    # voxels) from a voxel that is not wall
    assert distance_transform_edt(walls).max() <= 0.1 * 48 / 2 + 1.0
    inserted = read("procedural:casting", {**opts, "inserts": 3})
    assert (inserted == 1.0).sum() > 0 and np.array_equal(inserted != 1.0, a == inserted)
    bored = read("procedural:casting", {**opts, "bores": 2})
    cleared = bored != a
    assert cleared.any() and np.all(bored[cleared] == 0.0)


def test_draws_are_valid_scenes_in_range():
    for family in families.FAMILIES:
        spec = families.draw(family, 10_000 + families.FAMILIES.index(family), 12)
        scene = scenes.load(spec)
        tau = float(families.sigma_t(scene).max()) * families.SIDE
        assert families.OPTICAL_DEPTH[0] * 0.999 <= tau <= families.OPTICAL_DEPTH[1] * 1.001
        assert -0.3 <= scene.medium.phase.mean_cosine() <= 0.95
        assert families.draw(family, 10_000, 12) == families.draw(family, 10_000, 12)
    assert families.TRAIN_SEEDS[1] <= families.HELD_OUT_SEEDS[0]


@pytest.fixture(scope="module")
def samples():
    return dataset.build(DRAWS, **TINY)


def test_targets_are_normalised_in_the_light_frame():
    light = scenes.Light("point", position=(0.0, 3.0, 0.0), intensity=(2.0, 2.0, 2.0))
    p = np.array([[0.0, 1.0, 0.0]])
    E = np.zeros((1, 3, 3))
    E[0, :, 1] = -0.5  # flowing down, away from the light: along l
    y, se = dataset.targets(light, p, np.full((1, 3), 0.5), E, np.zeros((1, 3)), np.zeros_like(E))
    assert np.allclose(y[0, :, 0], 0.5 / 0.5) and np.allclose(y[0, :, 1], 0.5 / 0.5)
    assert np.allclose(y[0, :, 2:], 0.0)


def test_cached_volumes_keep_points_and_targets_not_descriptors(tmp_path):
    """A probed volume's cache file holds its points and targets; the descriptor is computed on
    reading (so a change of descriptor needs no new probes) and equals the fresh one; a file of
    the earlier format (no points) draws the same points again from the seed."""
    spec = families.draw(*DRAWS[0])
    fresh = dataset.volume_samples(spec, TINY["points"], TINY["spp"], DRAWS[0][1], tmp_path)
    (path,) = tmp_path.iterdir()
    with np.load(path) as npz:
        assert "X" not in npz and npz["points"].shape == (TINY["points"], 3)
        old = {k: npz[k] for k in ("Y", "SE", "wall_s")}
    again = dataset.volume_samples(spec, TINY["points"], TINY["spp"], DRAWS[0][1], tmp_path)
    np.savez(path, **old)  # the earlier format: no points
    earlier = dataset.volume_samples(spec, TINY["points"], TINY["spp"], DRAWS[0][1], tmp_path)
    for got in (again, earlier):
        for a, b in zip(got[:3], fresh[:3], strict=True):
            assert np.array_equal(a, b)
    assert fresh[0].shape == (3 * TINY["points"], len(field.DESCRIPTOR))


def test_tiny_training_lowers_its_loss(samples):
    assert len(samples) == len(DRAWS) * TINY["points"] * 3
    assert np.isfinite(samples.Y).all() and (samples.Y[:, 0] >= 0).all()
    options = train_mod.Options(width=8, blocks=1, steps=200, batch=256, lr=3e-2, evaluate_every=50)
    tr, va, _, _ = train_mod.split(samples)
    result = train_mod.train(tr, va, options)
    curves = result.curves
    assert curves["train"][-1] < 0.7 * curves["initial_train"], curves
    again = train_mod.train(tr, va, options)
    assert np.array_equal(result.network.packed(), again.network.packed())  # deterministic
    other = train_mod.train(tr, va, train_mod.Options(**{**options.__dict__, "seed": 1}))
    assert not np.array_equal(result.network.packed(), other.network.packed())


def test_the_loss_scale_is_the_neighbours_mean_and_ignores_the_sample_itself():
    """learn.dataset.neighbour_scale against brute force; a sample's own φ̃ (its noise) does
    not move its own scale — so the loss's weight cannot correlate with the target's error."""
    rng = np.random.default_rng(2)
    points, phi = rng.random((50, 3)), rng.random((50, 3))
    got = dataset.neighbour_scale(points, phi, k=4)
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    nearest = np.argsort(d, axis=1)[:, :4]
    assert np.allclose(got, phi[nearest].mean(1))
    bumped = phi.copy()
    bumped[7] *= 100.0
    again = dataset.neighbour_scale(points, bumped, k=4)
    assert np.allclose(again[7], got[7])
    assert not np.allclose(again, got)  # but its neighbours' scales move


def test_fit_keeps_the_try_of_lowest_validation_loss(samples):
    options = train_mod.Options(width=4, blocks=1, steps=20, batch=128, lr=3e-2, evaluate_every=10)
    result, _, _ = learn_run.fit(samples, train_mod.Options(**{**options.__dict__, "tries": 3}))
    tries = result.curves["tries"]
    assert [t["seed"] for t in tries] == [0, 1, 2]
    best = min(tries, key=lambda t: t["val"])
    assert result.curves["kept_seed"] == best["seed"] and result.curves["val"][-1] == best["val"]
    alone, _, _ = learn_run.fit(
        samples, train_mod.Options(**{**options.__dict__, "seed": best["seed"]})
    )
    assert np.array_equal(alone.network.packed(), result.network.packed())


def test_an_ablation_changes_the_inputs_not_the_loss(samples):
    """Dropping ḡ (or any input) replaces it in what the network sees; the loss still weighs
    each sample by its own ḡ and σt (a dropped ḡ once re-weighted the loss of the ablation)."""
    mean, _ = train_mod.normalisation(samples.X)
    full = train_mod._tensors(torch, samples.X, samples.Y, samples.scale, mean, ())
    dropped = train_mod._tensors(torch, samples.X, samples.Y, samples.scale, mean, ("g",))
    g = field.DESCRIPTOR.index("g")
    assert not torch.equal(full[0][:, g], dropped[0][:, g])
    for a, b in zip(full[1:], dropped[1:], strict=True):
        assert torch.equal(a, b)


def test_torch_forward_matches_numpy(samples, tmp_path):
    rng = np.random.default_rng(3)
    net = netmod.initial_network(seed=4, width=16, blocks=2)
    mean, std = train_mod.normalisation(samples.X)
    net = netmod.Network(**{**net.arrays(), "mean": mean, "std": std})
    X = np.concatenate([samples.X, rng.normal(0, 2, (500, samples.X.shape[1]))]).astype(np.float32)
    got = train_mod.torch_field(net)(torch.tensor(X)).detach().numpy()
    path = net.save(tmp_path / "w.npz")
    loaded = field.load_network(path)
    want = field.forward(loaded, X)
    assert np.abs(got - want).max() <= 1e-5 * max(1.0, np.abs(want).max())
    assert np.array_equal(
        train_mod.to_network(train_mod.torch_field(loaded)).packed(), net.packed()
    )


def test_cli_trains_writes_weights_and_manifest(capsys, tmp_path):
    out = tmp_path / "net.npz"
    code, stdout, err = run(
        capsys, "train", "--volumes", 1, 1, "--points", 100, "--spp", 8, "--steps", 20,
        "--width", 4, "--resolution", 12, 8, "--families", "blob", "shell", "--extra",
        "casting:1:8", "--no-cache", "--quiet", "-o", out,
    )  # fmt: skip
    assert code == 0, err
    net = field.load_network(out)
    assert (net.width, net.blocks) == (4, 1)
    doc = json.loads(out.with_suffix(".json").read_text())
    assert doc["data"]["volumes"] == 3 and doc["data"]["spp"] == 8
    assert [v["resolution"] for v in doc["volumes"]] == [12, 8, 8]
    assert doc["data"]["resolutions"] == [8, 12]
    assert "--volumes 1 1 " in doc["command"] and "--resolution 12 8 " in doc["command"]
    assert "--extra casting:1:8 " in doc["command"]
    # the extra block after the others, with the seed that follows theirs
    assert [(v["family"], v["seed"]) for v in doc["volumes"]] == [
        ("blob", 10_000),
        ("shell", 10_001),
        ("casting", 10_002),
    ]
    assert all(len(v["volume_hash"]) == 64 for v in doc["volumes"])
    assert doc["versions"]["torch"] == torch.__version__
    assert sorted(p.name for p in tmp_path.iterdir()) == ["net.json", "net.npz"]


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["--width", "0"], "--width"),
        (["--volumes", "1"], "--volumes"),
        (["--volumes", "2", "2", "2", "--resolution", "16", "32"], "--volumes"),
        (["--spp", "1"], "--spp"),
        (["--families", "teapot"], "--families"),
        (["--extra", "casting:3"], "--extra"),
        (["--extra", "teapot:3:32"], "--extra"),
        (["--extra", "casting:0:32"], "--extra"),
        (["--lr", "-1"], "--lr"),
        (["-o", "weights.txt"], ".npz"),
        (["-o", str(netmod.WEIGHTS)], "--force"),
    ],
)
def test_cli_refuses_bad_input_in_one_line(capsys, tmp_path, argv, needle):
    argv = argv if "-o" in argv else [*argv, "-o", str(tmp_path / "w.npz")]
    code, _, err = run(capsys, "train", *argv)
    one_line_exit_2(code, err, needle)
    assert not list(tmp_path.iterdir())


def test_cli_without_torch_says_so(capsys, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "torch", None)  # import torch → ImportError
    code, _, err = run(capsys, "train", "-o", tmp_path / "w.npz")
    one_line_exit_2(code, err, "PyTorch", "volumelight[train]")
    assert not list(tmp_path.iterdir())


def _library_hashes():
    """The library's procedural scenes' volume hashes (the datasets' grids are real data, of
    other shapes; ``tools/learned_results.py`` checks them too, with ``learn.evaluate.leaks``,
    before it measures them: hashing them here would cost a minute)."""
    out = {}
    for name in scenes.library():
        scene = scenes.load(name)
        if isinstance(scene.volume.source, Procedural):
            out[name] = families.volume_hash(scene)
    return out


def test_no_evaluated_volume_is_in_the_shipped_training_manifest():
    """DESIGN, "Probes and learned fields": the library's scenes and the held-out draws are
    not among the shipped network's training volumes, and its seeds are the training range."""
    assert netmod.WEIGHTS.exists(), netmod.WEIGHTS  # shipped as package data
    doc = learn_run.load_manifest()
    trained = {v["volume_hash"] for v in doc["volumes"]}
    assert len(trained) == doc["data"]["volumes"]
    lo, hi = families.TRAIN_SEEDS
    assert all(lo <= v["seed"] < hi for v in doc["volumes"])
    held_out = {
        f"{f}-{s}": families.volume_hash(families.draw(f, s))
        for f, s in families.seeds(2 * len(families.FAMILIES), families.HELD_OUT_SEEDS[0])
    }
    evaluated = {**_library_hashes(), **held_out}
    assert len(evaluated) >= 18
    assert not trained & set(evaluated.values()), [n for n, h in evaluated.items() if h in trained]


def test_the_leak_check_finds_a_trained_volume(tmp_path):
    from learn import evaluate

    scene_map = {"sphere-thin": scenes.load("sphere-thin"), "blob-20003": None}
    scene_map["blob-20003"] = scenes.load(families.draw("blob", 20_003, 12))
    manifest = {"volumes": [{"volume_hash": families.volume_hash(scene_map["sphere-thin"])}]}
    (tmp_path / "w.json").write_text(json.dumps(manifest))
    assert evaluate.leaks(scene_map, tmp_path / "w.npz") == ["sphere-thin"]
    ref = type("Ref", (), {"pixels": np.ones((2, 2, 3)), "stderr": np.zeros((2, 2, 3))})
    s = evaluate.score(np.full((2, 2, 3), 1.1), ref)
    assert np.isclose(s["relmse"], 0.01 / 1.01) and np.isclose(s["bias"], 0.1) and s["noise"] == 0
