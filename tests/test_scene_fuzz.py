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
