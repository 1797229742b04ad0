"""The scene vocabulary: validation, volume loaders, classification, phase functions, images."""

import copy
import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest

import scenes
from scenes import SceneError, read_exr
from scenes.data import DATASETS
from scenes.image import Image
from scenes.sampling import sample_trilinear
from scenes.sources import read
from scenes.transfer import lookup_table

ROOT = Path(__file__).resolve().parents[1]

BASE = {
    "name": "t",
    "volume": {"source": "procedural:sphere", "resolution": 8, "extent": [2.0, 2.0, 2.0]},
    "transfer": {
        "points": [
            {"value": 0.0, "extinction": 0.0, "albedo": 0.9},
            {"value": 1.0, "extinction": 1.0, "albedo": [0.9, 0.8, 0.7]},
        ]
    },
    "medium": {"density_scale": 4.0, "phase": {"type": "hg", "g": 0.5}},
    "light": {"type": "directional", "direction": [0.0, -1.0, 0.3], "irradiance": [4, 4, 4]},
    "camera": {
        "type": "perspective",
        "origin": [0, 0, 3],
        "target": [0, 0, 0],
        "fov": 35.0,
        "resolution": [16, 16],
    },
}


def with_change(path, value):
    d = copy.deepcopy(BASE)
    node = d
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if p.isdigit() else node[p]
    if value is DELETE:
        del node[parts[-1]]
    else:
        node[int(parts[-1]) if parts[-1].isdigit() else parts[-1]] = value
    return d


DELETE = object()


@pytest.mark.parametrize(
    "path, value, key",
    [
        ("colour", 1, "colour"),  # unknown top-level key
        ("light.colour", [1, 1, 1], "light.colour"),  # unknown nested key
        ("volume.resolution", "big", "volume.resolution"),  # wrong type
        ("medium.density_scale", "4", "medium.density_scale"),  # wrong type
        ("transfer.points.1.albedo", [0.9, 1.2, 0.7], "transfer.points[1].albedo[1]"),
        ("transfer.points.0.albedo", -0.1, "transfer.points[0].albedo[0]"),
        ("medium.phase", {"type": "hg", "g": 1.0}, "medium.phase.g"),
        ("medium.phase", {"type": "hg", "g": -1.5}, "medium.phase.g"),
        ("volume.extent", [2.0, 0.0, 2.0], "volume.extent[1]"),
        ("volume.extent", [2.0, -1.0, 2.0], "volume.extent[1]"),
        ("light.direction", [0.0, 0.0, 0.0], "light.direction"),
        ("camera.target", [0, 0, 3], "camera.target"),  # origin == target
        ("camera.up", [0, 0, 1], "camera.up"),  # up parallel to view
        ("camera.fov", 180.0, "camera.fov"),
        ("camera.resolution", [16], "camera.resolution"),
        ("medium.density_scale", 0.0, "medium.density_scale"),
        ("medium.density_scale", float("nan"), "medium.density_scale"),
        ("transfer.points", [], "transfer.points"),
        ("transfer.points.1.value", 0.0, "transfer.points[1].value"),  # not increasing
        ("transfer.classification", "mid", "transfer.classification"),
        ("volume.source", "procedural:teapot", "volume.source"),
        ("volume.source", "dataset:teapot", "volume.source"),
        ("volume.source", "volume.xyz", "volume.source"),
        ("volume.normalize", [1.0, 0.5], "volume.normalize"),
        ("volume.axes", ["x", "x", "z"], "volume.axes"),
        ("camera", DELETE, "camera"),
    ],
)
def test_validation_error_names_the_key(path, value, key):
    with pytest.raises(SceneError) as err:
        scenes.load(with_change(path, value))
    assert f": {key}: " in str(err.value)
    assert str(err.value).startswith("<dict>: ")


@pytest.mark.parametrize(
    "array, problem",
    [
        (np.full((4, 4, 4), np.nan, dtype=np.float32), "non-finite"),
        (np.full((4, 4, 4), np.inf, dtype=np.float32), "non-finite"),
        (np.concatenate([np.ones((2, 4, 4)), -np.ones((2, 4, 4))]).astype(np.float32), "negative"),
        (np.zeros((0, 4, 4), dtype=np.float32), "non-empty"),
        (np.ones((4, 4), dtype=np.float32), "3D grid"),
        (np.zeros((4, 4, 4), dtype=np.float32), "degenerate"),
    ],
)
def test_bad_volume_values_are_rejected_with_the_key(array, problem):
    scene = scenes.load(with_change("volume", {"source": array}))
    with pytest.raises(SceneError) as err:
        _ = scene.values
    assert problem in str(err.value)
    assert "volume." in str(err.value)


def test_missing_and_unparsable_files_name_the_file(tmp_path):
    with pytest.raises(SceneError) as err:
        scenes.load(tmp_path / "nope.toml")
    assert "nope.toml" in str(err.value)
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[volume\n")
    with pytest.raises(SceneError) as err:
        scenes.load(bad)
    assert str(bad) in str(err.value) and "TOML" in str(err.value)
    ref = tmp_path / "ref.toml"
    ref.write_text("""name = "x"
[volume]
source = "missing.npy"
[transfer]
points = [{ value = 0.0, extinction = 1.0, albedo = 0.5 }]
[light]
direction = [0, -1, 0]
[camera]
origin = [0, 0, 3]
target = [0, 0, 0]
fov = 30.0
resolution = [8, 8]
""")
    scene = scenes.load(ref)
    with pytest.raises(SceneError) as err:
        _ = scene.values
    assert str(ref) in str(err.value) and "volume.source" in str(err.value)
    assert "missing.npy" in str(err.value)


def test_toml_and_dict_give_the_same_scene(tmp_path):
    import tomllib

    path = scenes.library()["sphere-thin"][0]
    with open(path, "rb") as f:
        as_dict = tomllib.load(f)
    a, b = scenes.load("sphere-thin"), scenes.load(as_dict)
    assert a.describe() == b.describe()
    assert np.array_equal(a.values, b.values)


def test_with_returns_a_new_validated_scene():
    s = scenes.load(BASE)
    t = s.with_({"medium.phase.g": -0.2, "light.direction": [1, 0, 0]})
    assert s.medium.phase.g == 0.5 and t.medium.phase.g == -0.2
    assert t.light.direction == (1.0, 0.0, 0.0)
    with pytest.raises(SceneError, match="medium.phase.g"):
        s.with_({"medium.phase.g": 1.0})


def test_library_has_exactly_the_scenes_the_readme_promises_and_all_load():
    readme = (ROOT / "README.md").read_text()
    table = readme.split("### The built-in scenes", 1)[1].split("\n\n", 2)[1]
    promised = re.findall(r"^\| `([a-z0-9-]+)` \|", table, flags=re.M)
    lib = scenes.library()
    assert sorted(promised) == sorted(lib)
    for name, (_path, description) in lib.items():
        assert description, name
        scene = scenes.load(name)
        assert scene.name == name
    used = {scenes.load(n).volume.source.key for n in lib}
    for ds in DATASETS:
        assert f"dataset:{ds}" in used, f"no built-in scene for dataset {ds}"


# ---- volume sources ------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["bonsai", "engine", "chest_ct", "smoke1", "cumulus"])
def test_dataset_loaders_shape_dtype_and_orientation(name):
    """Each dataset reads as [z, y, x]; a known voxel agrees with the library's own reader."""
    if scenes.data.locate(name) is None:
        pytest.skip(f"dataset {name} absent here (volumelight data fetch {name}); CI has them")
    import nibabel
    import nrrd

    ds = DATASETS[name]
    grid = read(f"dataset:{name}", {}, None)
    assert grid.shape == ds.shape
    path = scenes.data.dataset_path(name)
    if ds.file.endswith(".nii.gz"):
        xyz = np.asarray(nibabel.load(str(path)).dataobj)  # [x, y, z]
        assert grid.dtype == np.uint8
    elif ds.file.endswith(".nrrd"):
        xyz, _ = nrrd.read(str(path))  # Fortran order: [x, y, z]
        assert grid.dtype == np.uint8
    else:
        xyz = np.load(path)[ds.key].transpose(2, 1, 0)  # stored [z, y, x]
        assert grid.dtype == np.float32
    x, y, z = np.unravel_index(np.argmax(xyz), xyz.shape)
    assert grid[z, y, x] == xyz[x, y, z] == grid.max()
    # An asymmetric voxel too: the first non-zero voxel in x-fastest order.
    flat = np.flatnonzero(grid.ravel())[0]
    z, y, x = np.unravel_index(flat, grid.shape)
    assert grid[z, y, x] == xyz[x, y, z]


def test_dataset_checksum_is_verified(tmp_path, monkeypatch):
    (tmp_path / DATASETS["smoke1"].file).write_bytes(b"not the smoke")
    monkeypatch.setenv("VOLUMELIGHT_DATA", str(tmp_path))
    with pytest.raises(SceneError, match="SHA-256"):
        read("dataset:smoke1", {}, None)
    monkeypatch.delenv("VOLUMELIGHT_DATA")
    with pytest.raises(SceneError, match="VOLUMELIGHT_DATA"):
        read("dataset:smoke1", {}, None)


def test_file_readers_agree_on_orientation(tmp_path):
    """One [z, y, x] array written through every format's own library reads back identically."""
    import nibabel
    import nrrd

    zyx = np.arange(3 * 4 * 5, dtype=np.float32).reshape(3, 4, 5)  # z=3, y=4, x=5
    np.save(tmp_path / "v.npy", zyx)
    np.savez(tmp_path / "v.npz", other=np.zeros(2), density=zyx)
    nibabel.save(nibabel.Nifti1Image(zyx.transpose(2, 1, 0), np.eye(4)), tmp_path / "v.nii.gz")
    nrrd.write(str(tmp_path / "v.nrrd"), zyx.transpose(2, 1, 0))  # pynrrd's default is [x, y, z]
    zyx.astype("<u2").tofile(tmp_path / "v.raw")
    with open(tmp_path / "v.vol", "wb") as f:  # Mitsuba: x fastest
        f.write(
            b"VOL"
            + bytes([3])
            + struct.pack("<5i", 1, 5, 4, 3, 1)
            + struct.pack("<6f", 0, 0, 0, 1, 1, 1)
        )
        f.write(zyx.astype("<f4").tobytes())
    options = {"v.npz": {"key": "density"}, "v.raw": {"shape": [3, 4, 5], "dtype": "<u2"}}
    for name in ["v.npy", "v.npz", "v.nii.gz", "v.nrrd", "v.raw", "v.vol"]:
        got = read(str(tmp_path / name), options.get(name, {}), None)
        assert np.array_equal(np.asarray(got, dtype=np.float32), zyx), name


def test_axes_option_maps_data_axes_to_world_axes():
    zyx = np.zeros((3, 4, 5), dtype=np.float32)
    zyx[2, 0, 1] = 1.0  # data z=2, y=0, x=1
    s = scenes.load(with_change("volume", {"source": zyx, "axes": ["x", "z", "-y"]}))
    g = s.values  # world [z, y, x] = [−y, z, x]
    assert g.shape == (4, 3, 5)
    assert g[3, 2, 1] == 1.0  # world z = flipped y=0 → 3


def test_the_cloud_in_voxel_chunks_is_the_cloud(monkeypatch):
    """procedural:cloud's Worley distances are taken a chunk of voxels at a time (at 256³ one
    chunk of all of them needed 24 GiB): chunks of 1000 voxels give the same grid, bit for
    bit, and the chunk is smaller than the 20³ grid, so the loop runs."""
    from scenes import procedural
    from scenes.sources import read

    opts = {"resolution": 20, "seed": 3, "frequency": 4.0}
    whole = read("procedural:cloud", opts)
    monkeypatch.setattr(procedural, "VOXEL_CHUNK", 1000)
    assert np.array_equal(read("procedural:cloud", opts), whole)
    assert whole.max() > 0


def test_procedural_volumes_are_deterministic_per_seed():
    a = scenes.load(
        with_change("volume", {"source": "procedural:cloud", "resolution": 16, "seed": 3})
    )
    b = scenes.load(
        with_change("volume", {"source": "procedural:cloud", "resolution": 16, "seed": 3})
    )
    c = scenes.load(
        with_change("volume", {"source": "procedural:cloud", "resolution": 16, "seed": 4})
    )
    assert np.array_equal(a.values, b.values)
    assert not np.array_equal(a.values, c.values)
    step = scenes.load(
        with_change(
            "volume",
            {
                "source": "procedural:step",
                "resolution": [8, 2, 2],
                "axis": "x",
                "normalize": "none",
            },
        )
    ).values
    assert np.array_equal(step[0, 0], [0, 0, 0, 0, 1, 1, 1, 1])


def test_trilinear_sampler_is_exact_on_linear_fields_and_clamps():
    zz, yy, xx = np.meshgrid(np.arange(5), np.arange(6), np.arange(7), indexing="ij")
    g = (xx + 10 * yy + 100 * zz).astype(float)
    rng = np.random.default_rng(0)
    idx = rng.uniform([0, 0, 0], [6, 5, 4], size=(50, 3))  # continuous (x, y, z) voxel index
    p = (idx + 0.5) / np.array([7, 6, 5])
    assert np.allclose(sample_trilinear(g, p), idx[:, 0] + 10 * idx[:, 1] + 100 * idx[:, 2])
    assert sample_trilinear(g, np.array([0.0, 0.0, 0.0])) == 0.0  # clamp to edge
    assert sample_trilinear(g, np.array([1.0, 1.0, 1.0])) == 6 + 50 + 400


# ---- classification -------------------------------------------------------------------------


def test_pre_and_post_classification_on_two_voxels():
    """Values 0 and 1 in two voxels, TF peaked at 0.5: pre interpolates classified voxels (0
    everywhere), post classifies the interpolated value (1 half way)."""
    grid = np.array([[[0.0, 1.0]]], dtype=np.float32)  # [z, y, x], x = 0, 1
    spec = with_change("volume", {"source": grid, "normalize": "none"})
    spec["transfer"] = {
        "points": [
            {"value": 0.0, "extinction": 0.0, "albedo": 0.5},
            {"value": 0.5, "extinction": 1.0, "albedo": 0.5},
            {"value": 1.0, "extinction": 0.0, "albedo": 0.5},
        ]
    }
    spec["medium"]["density_scale"] = 2.0
    pre = scenes.load(spec)
    g = pre.optical()
    assert g.supersample == 1 and np.array_equal(g.sigma_t.ravel(), [0.0, 0.0])
    assert sample_trilinear(g.sigma_t, np.array([0.5, 0.5, 0.5])) == 0.0
    post = pre.with_({"transfer.classification": "post", "transfer.supersample": 2})
    g = post.optical()
    # Fine voxel centres at x = 1/8, 3/8, 5/8, 7/8 read values 0, 1/4, 3/4, 1 → σt 0, 1, 1, 0.
    assert g.supersample == 2
    assert np.allclose(g.sigma_t[0, 0], [0.0, 1.0, 1.0, 0.0])
    table = lookup_table(post.transfer, 4097)
    assert table[2048, 3] == 1.0 and table[0, 3] == 0.0


def test_default_indirect_attenuation_is_the_diffusion_coefficient():
    s = scenes.load(BASE)
    a, g = 0.9, 0.5
    assert s.transfer.points[0].indirect[0] == pytest.approx(math.sqrt(3 * (1 - a) * (1 - g * a)))


# ---- phase functions ------------------------------------------------------------------------

# (spec, mean cosine in closed form). Tabulated tables are piecewise linear in μ = cos θ:
# [1, 3] is p ∝ 2 + μ (mean cosine 1/6); [0, 1, 2] is p ∝ 1 + μ (1/3); [1, 0, 1] is p ∝ |μ| (0);
# [0, 0, 1] is p ∝ max(μ, 0) (2/3).
PHASES = [
    ({"type": "isotropic"}, 0.0),
    ({"type": "hg", "g": 0.0}, 0.0),
    ({"type": "hg", "g": 0.6}, 0.6),
    ({"type": "hg", "g": -0.3}, -0.3),
    ({"type": "hg", "g": 0.9}, 0.9),
    ({"type": "rayleigh"}, 0.0),
    ({"type": "tabulated", "values": [1.0, 3.0]}, 1 / 6),
    ({"type": "tabulated", "values": [0.0, 1.0, 2.0]}, 1 / 3),
    ({"type": "tabulated", "values": [1.0, 0.0, 1.0]}, 0.0),
    ({"type": "tabulated", "values": [0.0, 0.0, 1.0]}, 2 / 3),
]


@pytest.mark.parametrize(
    "spec, mean_cosine",
    PHASES,
    ids=lambda s: f"{s['type']}{s.get('g', s.get('values', ''))}" if isinstance(s, dict) else "",
)
def test_phase_functions_are_normalised_with_the_right_mean_cosine(spec, mean_cosine):
    p = scenes.phase_from_spec(spec)
    mu = np.linspace(-1, 1, 200001)
    assert 2 * math.pi * np.trapezoid(p(mu), mu) == pytest.approx(1.0, abs=1e-6)
    assert 2 * math.pi * np.trapezoid(mu * p(mu), mu) == pytest.approx(mean_cosine, abs=1e-6)
    assert p.mean_cosine() == pytest.approx(mean_cosine, abs=1e-9)


def test_isotropic_is_one_over_four_pi_and_hg_peaks_forward():
    assert scenes.phase_from_spec({"type": "isotropic"})(0.3) == pytest.approx(1 / (4 * math.pi))
    hg = scenes.phase_from_spec({"type": "hg", "g": 0.7})
    assert hg(1.0) > hg(0.0) > hg(-1.0)  # cos θ = 1: light continuing toward the eye


# ---- images --------------------------------------------------------------------------------


def test_exr_round_trip_is_bit_exact_with_metadata(tmp_path):
    rng = np.random.default_rng(1)
    pixels = (rng.standard_normal((7, 9, 3)) * 1e3).astype(np.float32)
    pixels[0, 0] = [np.float32(1e-38), np.float32(3.4e38), -0.0]
    err = rng.random((7, 9, 3)).astype(np.float32)
    meta = {"renderer": "test", "nested": {"spp": 16, "g": 0.25}, "list": [1, 2.5]}
    path = Image(pixels, meta, {"stderr": err}).write_exr(tmp_path / "x.exr")
    back = read_exr(path)
    assert back.pixels.dtype == np.float32
    assert back.pixels.tobytes() == pixels.tobytes()
    assert back.stderr.tobytes() == err.tobytes()
    assert back.meta == meta
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


def test_png_preview_is_written_beside_the_data(tmp_path):
    import matplotlib.image

    img = Image(np.full((4, 6, 3), 0.5, dtype=np.float32))
    img.save_png(tmp_path / "p.png")
    png = matplotlib.image.imread(tmp_path / "p.png")
    assert png.shape[:2] == (4, 6)
    # 0.5 → Reinhard 1/3 → sRGB ≈ 0.6136
    assert png[0, 0, 0] == pytest.approx(0.6136, abs=2 / 255)
