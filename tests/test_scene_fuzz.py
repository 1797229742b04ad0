"""Property: any scene dict gives a validated Scene or one SceneError — never another
exception, never a non-finite image. Scene dicts are drawn by replacing, adding or deleting
keys of a small valid scene with values of every type, including the extremes of float64."""

import copy
import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import approx
import scenes
from scenes import SceneError

BASE = {
    "name": "fuzz",
    "volume": {"source": "procedural:gaussian", "resolution": 6, "extent": [2.0, 2.0, 2.0]},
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
        "origin": [0, 0, 4],
        "target": [0, 0, 0],
        "fov": 35.0,
        "resolution": [6, 6],
    },
    "approx": {"slices": 6, "light_resolution": 8},
}
PATHS = [
    "name",
    "description",
    "volume.source",
    "volume.resolution",
    "volume.extent",
    "volume.normalize",
    "volume.axes",
    "volume.sigma",
    "volume.seed",
    "volume.center",
    "transfer.classification",
    "transfer.supersample",
    "transfer.points",
    "transfer.points.0.extinction",
    "transfer.points.1.albedo",
    "transfer.points.1.value",
    "transfer.points.1.indirect",
    "transfer.points.0.surface",
    "medium",
    "medium.density_scale",
    "medium.phase",
    "medium.phase.g",
    "medium.phase.type",
    "light",
    "light.type",
    "light.direction",
    "light.irradiance",
    "light.position",
    "light.intensity",
    "camera.type",
    "camera.origin",
    "camera.target",
    "camera.up",
    "camera.fov",
    "camera.height",
    "camera.resolution",
    "approx",
    "approx.slices",
    "approx.blur_radius",
    "approx.mode",
    "approx.perturb",
    "reference",
    "reference.spp",
    "extra",
    "volume.extra",
    "light.extra",
]
EXTREMES = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    1e-300,
    5e-324,
    1e300,
    -1e300,
    1.7976931348623157e308,
    math.inf,
    -math.inf,
    math.nan,
    2**31,
    2**63,
    -(2**63),
    10**30,
]
scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.sampled_from(EXTREMES),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.sampled_from(
        [
            "procedural:sphere",
            "procedural:cloud",
            "dataset:nope",
            "x.npy",
            "hg",
            "tabulated",
            "point",
            "orthographic",
            "post",
        ]
    ),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)
    ),
    max_leaves=8,
)
edits = st.lists(
    st.tuples(st.sampled_from(PATHS), st.one_of(st.just("<delete>"), values)),
    min_size=1,
    max_size=4,
)


def edited(spec, path, value):
    node = spec
    parts = path.split(".")
    for part in parts[:-1]:
        key = int(part) if part.isdigit() else part
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            return
        if not isinstance(node, (dict, list)):
            return
    last = int(parts[-1]) if parts[-1].isdigit() else parts[-1]
    try:
        if value == "<delete>":
            del node[last]
        else:
            node[last] = value
    except (KeyError, IndexError, TypeError):
        pass


@settings(max_examples=250, deadline=None, suppress_health_check=list(HealthCheck))
@given(edits)
def test_any_scene_dict_is_a_scene_or_one_scene_error_and_renders_finite(changes):
    spec = copy.deepcopy(BASE)
    for path, value in changes:
        edited(spec, path, value)
    try:
        scene = scenes.load(spec)
        if (
            scene.volume.source.key.startswith("procedural:")
            and np.prod(scene.volume.source.options["resolution"]) > 32**3
        ):
            scene = scene.with_({"volume.resolution": 8})  # keep the property test quick
        if max(scene.camera.resolution) > 16:
            scene = scene.with_({"camera.resolution": [8, 8]})
        if scene.approx.get("slices", 6) > 16:
            scene = scene.with_({"approx.slices": 8})
        image = approx.render(scene)
    except (SceneError, approx.UnsupportedGeometry) as err:
        assert "\n" not in str(err) and str(err)
        return
    assert np.isfinite(image.pixels).all()


# -- cameras inside and outside the box, f16 settings, tabulated phases of any length -------

coordinate = st.floats(-6.0, 6.0, allow_nan=False)
cameras = st.fixed_dictionaries(
    {
        "type": st.sampled_from(["perspective", "orthographic"]),
        # inside the 2-unit box about a third of the time
        "origin": st.one_of(
            st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
            st.lists(coordinate, min_size=3, max_size=3),
        ),
        "direction": st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
        "lens": st.floats(1.0, 120.0),
    }
)
phases = st.one_of(
    st.builds(lambda g: {"type": "hg", "g": g}, st.floats(-1.0, 1.0)),
    st.builds(
        lambda n, head, seed: {
            "type": "tabulated",
            "values": [
                float(v) for v in np.random.default_rng(seed).choice([0.0, 0.5, 3.0, 1e3], n)
            ][: n - len(head)]
            + head,
        },
        st.integers(2, 5000),
        st.lists(st.floats(0.0, 1e6), max_size=2),
        st.integers(0, 2**16),
    ),
)


def _camera_spec(draw: dict) -> dict:
    origin = draw["origin"]
    target = [o + d for o, d in zip(origin, draw["direction"], strict=True)]
    lens = {"fov": draw["lens"]} if draw["type"] == "perspective" else {"height": draw["lens"] / 30}
    return {"type": draw["type"], "origin": origin, "target": target, "resolution": [4, 4], **lens}


@settings(max_examples=15, deadline=None, suppress_health_check=list(HealthCheck))
@given(
    cameras,
    phases,
    st.sampled_from(["f32", "f16"]),
    st.sampled_from([1e-3, 4.0, 1e3, 1e5, 1e7]),
    st.sampled_from([1e-6, 0.75, 40.0, 1e4]),
)
def test_cameras_f16_and_long_phase_tables_give_an_image_or_one_line(
    camera, phase, precision, power, density
):
    """Each draw gives a validated scene and a finite image from both renderers, or exactly
    one SceneError / SettingsError / UnsupportedGeometry line (issue 23: classes 1, 2, 3)."""
    import reference

    spec = copy.deepcopy(BASE)
    spec["camera"] = _camera_spec(camera)
    spec["medium"] = {"density_scale": density, "phase": phase}
    spec["light"]["irradiance"] = power
    spec["approx"] = {"slices": 4, "light_resolution": 8, "precision": precision}
    for render in (
        lambda scene: approx.render(scene).pixels,
        lambda s: reference.render(s, "single", spp=2, seeds=2, cache=False).pixels,
    ):
        try:
            pixels = render(scenes.load(spec))
        except (SceneError, approx.UnsupportedGeometry) as err:  # SettingsError, RenderError
            assert "\n" not in str(err) and ": " in str(err)
            continue
        assert np.isfinite(pixels).all()
