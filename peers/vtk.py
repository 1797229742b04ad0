"""The VTK peer: a scene rendered with VTK's GPU ray caster and its volumetric scattering
(``vtkGPUVolumeRayCastMapper``, VTK ≥ 9.2), an optional extra (``pip install .[vtk]``).

VTK's units are not physical: the models table measures its image as rendered and, like
every row, after its best single scale (:func:`reports.measures.temporal.best_scale`);
:func:`fit_scale` (least squares over the covered pixels) compares the shape of its light in
the tests. The scene maps onto VTK as follows (docs/DESIGN.md, "Units and conventions" on our side):

=================== =========================================================================
ours                VTK
=================== =========================================================================
camera              ``vtkCamera`` position / focal point / view up, vertical ``ViewAngle`` = fov
                    (orthographic: parallel projection, ``ParallelScale`` = height / 2);
                    window size = resolution
volume grid         ``vtkImageData`` of the normalised scalar, points at voxel centres
                    (spacing extent / N, origin −extent/2 + spacing/2): VTK's volume stops
                    half a voxel inside our box, where the scalar is clamped anyway
σt = density_scale  scalar opacity α(v) = 1 − exp(−σt(v) u) with ``ScalarOpacityUnitDistance``
· extinction(v)     u = the smallest voxel spacing (VTK corrects α to its step: 1 − (1 − α)^{Δ/u});
                    sampled at :data:`TABLE_SIZE` values (classification after interpolation:
                    VTK classifies the interpolated scalar, our ``post``)
albedo              colour transfer function = albedo(v), RGB
light               one ``vtkLight`` (scene light), colour = irradiance / max(irradiance),
                    intensity 1; a directional light as a light at infinity along −direction;
                    a point light as a positional light with a 180° cone
phase               ``ScatteringAnisotropy`` = the phase's mean cosine (VTK's phase is HG)
scattering          ``Shade`` on, ambient 0, diffuse 1, specular 0;
                    ``VolumetricScatteringBlending`` 2 (volumetric scattering only, no
                    gradient shading), ``GlobalIlluminationReach`` 1 (shadow rays through the
                    whole volume)
radiance            linear 8-bit RGB read back (no gamma); × the fitted global scale
=================== =========================================================================

The absolute brightness (irradiance, 1/4π, whatever VTK's model leaves out) is all in the one
fitted scale; what the comparison measures is VTK's shape of the light.

VTK renders in a child process: its EGL window initialises and terminates the process's EGL
display, which moderngl's context (:mod:`approx.context`) shares. :func:`job` is the mapping
(plain data, testable without VTK); the child builds VTK's pipeline from it alone.
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import scenes
from scenes import Image, RenderError
from scenes.transfer import TABLE_CHANNELS

TABLE_SIZE = 256  # transfer-function samples handed to VTK
SCATTERING_BLENDING = 2.0  # VTK: 2 = the volumetric scattering model only
ILLUMINATION_REACH = 1.0  # VTK: 1 = shadows from the whole volume


def available() -> str | None:
    """None if VTK's volumetric scattering can be used here, else why not (one line)."""
    try:
        import vtkmodules.vtkRenderingVolume as volume
    except ImportError:
        return "VTK not installed (pip install '.[vtk]')"
    if not hasattr(volume.vtkGPUVolumeRayCastMapper, "SetVolumetricScatteringBlending"):
        from vtkmodules.vtkCommonCore import vtkVersion

        return f"VTK {vtkVersion.GetVTKVersion()} has no volumetric scattering (needs ≥ 9.2)"
    return None


def job(scene, supersample: int = 1) -> dict:
    """What VTK is told about ``scene`` (the module docstring's table), as plain data."""
    scene = scenes.load(scene)
    light, camera = scene.light, scene.camera
    if light.type not in ("directional", "point"):
        raise ValueError("the VTK peer maps directional and point lights only")
    values = np.ascontiguousarray(scene.values, dtype=np.float32)
    extent = np.asarray(scene.volume.extent, dtype=float)
    spacing = extent / values.shape[::-1]
    unit = float(spacing.min())
    table = scene.table(TABLE_SIZE)
    sigma_t = scene.medium.density_scale * table[:, TABLE_CHANNELS.index("extinction")]
    power = np.asarray(light.irradiance if light.type == "directional" else light.intensity, float)
    k = int(supersample)
    return {
        "values": values,
        "spacing": spacing,
        "origin": -extent / 2 + spacing / 2,
        "knots": np.linspace(0.0, 1.0, TABLE_SIZE),
        "opacity": 1.0 - np.exp(-sigma_t * unit),
        "colour": table[:, [TABLE_CHANNELS.index(c) for c in ("albedo_r", "albedo_g", "albedo_b")]],
        "unit": unit,
        "anisotropy": float(scene.medium.phase.mean_cosine()),
        "light": {
            "positional": light.type == "point",
            "colour": power / power.max() if power.max() > 0 else power,  # black: stays black
            "position": (
                np.asarray(light.position, float)
                if light.type == "point"
                else -np.asarray(light.direction, float) / np.linalg.norm(light.direction)
            ),
        },
        "camera": {
            "position": camera.origin,
            "focal_point": camera.target,
            "up": camera.up,
            "parallel_scale": camera.height / 2 if camera.type == "orthographic" else None,
            "view_angle": camera.fov,
        },
        "size": (camera.resolution[0] * k, camera.resolution[1] * k),
        "supersample": k,
    }


def render(scene, supersample: int = 1, frames: int = 3) -> Image:
    """``scene`` through VTK, in a child process: (H, W, 3) linear RGB in VTK's units (8-bit
    quantised, k×k rays per pixel box-averaged), row 0 at the top. ``frames`` frames are
    drawn (the first compiles VTK's shaders); ``frame_s`` is the last one's render and
    read-back, and the layer ``previous_frame`` is the frame before it (repeatability)."""
    return render_all([scene], supersample, frames)[0]


def render_all(scenes_, supersample: int = 1, frames: int = 3) -> list:
    """:func:`render` of several scenes (an orbit's views) in one child process."""
    why = available()
    if why:
        raise ImportError(why)
    specs = [job(s, supersample) for s in scenes_]
    with tempfile.TemporaryDirectory(prefix="volumelight-vtk-") as tmp:
        request, answer = Path(tmp) / "job.pickle", Path(tmp) / "image.pickle"
        request.write_bytes(pickle.dumps((specs, frames)))
        root = str(Path(__file__).resolve().parents[1])  # this copy of the packages, first
        env = {
            **os.environ,
            "PYTHONPATH": os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))),
        }
        done = subprocess.run(
            [sys.executable, "-m", "peers.vtk", str(request), str(answer)],
            env=env,
            capture_output=True,
            text=True,
        )
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or [f"exit code {done.returncode}"])[-1]
            source = scenes.load(scenes_[0]).source
            raise RenderError(f"VTK failed to render: {last}", "vtk", source)
        drawn = pickle.loads(answer.read_bytes())
    return [_image(spec, *result) for spec, result in zip(specs, drawn)]


def _image(spec: dict, shots: list, frame_s: list, meta: dict) -> Image:
    k = spec["supersample"]
    height, width = shots[-1].shape[0] // k, shots[-1].shape[1] // k

    def boxed(rgb8):
        return (rgb8 / 255.0).reshape(height, k, width, k, 3).mean(axis=(1, 3)).astype(np.float32)

    layers = {"previous_frame": boxed(shots[-2])} if len(shots) > 1 else {}
    return Image(
        boxed(shots[-1]),
        {"renderer": "vtk", "frame_s": frame_s[-1], "frames_s": frame_s, "supersample": k, **meta},
        layers,
    )


def _volume(spec: dict):
    """The VTK volume actor: the grid, its transfer functions and the scattering mapper."""
    from vtkmodules import vtkCommonDataModel, vtkRenderingCore, vtkRenderingVolume
    from vtkmodules.util import numpy_support

    values = spec["values"]
    grid = vtkCommonDataModel.vtkImageData()
    grid.SetDimensions(*values.shape[::-1])
    grid.SetSpacing(*spec["spacing"])
    grid.SetOrigin(*spec["origin"])
    grid.GetPointData().SetScalars(
        numpy_support.numpy_to_vtk(values.ravel(), deep=True)
    )  # x fastest
    opacity = vtkCommonDataModel.vtkPiecewiseFunction()
    colour = vtkRenderingCore.vtkColorTransferFunction()
    for v, a, c in zip(spec["knots"], spec["opacity"], spec["colour"]):
        opacity.AddPoint(float(v), float(a))
        colour.AddRGBPoint(float(v), *map(float, c))
    prop = vtkRenderingCore.vtkVolumeProperty()
    prop.SetScalarOpacity(opacity)
    prop.SetColor(colour)
    prop.SetScalarOpacityUnitDistance(spec["unit"])
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOn()
    prop.SetAmbient(0.0)
    prop.SetDiffuse(1.0)
    prop.SetSpecular(0.0)
    prop.SetScatteringAnisotropy(spec["anisotropy"])
    mapper = vtkRenderingVolume.vtkGPUVolumeRayCastMapper()
    mapper.SetInputData(grid)
    mapper.SetAutoAdjustSampleDistances(False)
    mapper.SetSampleDistance(spec["unit"] / 2)
    mapper.SetUseJittering(False)
    mapper.SetVolumetricScatteringBlending(SCATTERING_BLENDING)
    mapper.SetGlobalIlluminationReach(ILLUMINATION_REACH)
    actor = vtkRenderingCore.vtkVolume()
    actor.SetMapper(mapper)
    actor.SetProperty(prop)
    return actor


def _renderer(spec: dict, actor):
    """A renderer with the scene's one light and camera around ``actor``."""
    from vtkmodules import vtkRenderingCore

    light = vtkRenderingCore.vtkLight()
    light.SetLightTypeToSceneLight()
    light.SetColor(*spec["light"]["colour"])
    light.SetIntensity(1.0)
    light.SetPositional(spec["light"]["positional"])
    light.SetConeAngle(180.0)
    light.SetPosition(*spec["light"]["position"])
    light.SetFocalPoint(0.0, 0.0, 0.0)
    renderer = vtkRenderingCore.vtkRenderer()
    renderer.SetBackground(0.0, 0.0, 0.0)
    renderer.AutomaticLightCreationOff()
    renderer.AddLight(light)
    renderer.AddVolume(actor)
    cam, view = renderer.GetActiveCamera(), spec["camera"]
    cam.SetPosition(*view["position"])
    cam.SetFocalPoint(*view["focal_point"])
    cam.SetViewUp(*view["up"])
    if view["parallel_scale"] is not None:
        cam.ParallelProjectionOn()
        cam.SetParallelScale(view["parallel_scale"])
    else:
        cam.SetViewAngle(view["view_angle"])
    renderer.ResetCameraClippingRange()
    return renderer


def _draw(spec: dict, frames: int):
    """In the child (``python -m peers.vtk JOB ANSWER``): VTK's pipeline from :func:`job`'s
    data; the last two frames as 8-bit RGB (row 0 at the top), every frame's time, the window
    class and VTK's version."""
    import vtkmodules.vtkRenderingOpenGL2  # noqa: F401  (registers the OpenGL window)
    import vtkmodules.vtkRenderingVolumeOpenGL2  # noqa: F401  (registers the GPU mapper)
    from vtkmodules import vtkCommonCore, vtkRenderingCore
    from vtkmodules.util import numpy_support

    vtkCommonCore.vtkObject.GlobalWarningDisplayOff()  # its X11 probe, before EGL
    vtkCommonCore.vtkLogger.SetStderrVerbosity(vtkCommonCore.vtkLogger.VERBOSITY_ERROR)
    renderer = _renderer(spec, _volume(spec))
    window = vtkRenderingCore.vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.SetMultiSamples(0)
    window.AddRenderer(renderer)
    width, height = spec["size"]
    window.SetSize(width, height)
    raw, times, shots = vtkCommonCore.vtkUnsignedCharArray(), [], []
    for _ in range(frames):
        start = time.perf_counter()
        window.Render()
        window.GetPixelData(0, 0, width - 1, height - 1, 0, raw, 0)
        times.append(time.perf_counter() - start)
        shots.append(numpy_support.vtk_to_numpy(raw).reshape(height, width, 3)[::-1].copy())
    meta = {"window": window.GetClassName(), "vtk": vtkCommonCore.vtkVersion.GetVTKVersion()}
    window.Finalize()
    return shots[-2:], times, meta


def fit_scale(image: np.ndarray, reference: np.ndarray, mask: np.ndarray) -> float:
    """The s minimising Σ (s x − y)² over the covered pixels (``mask``, all channels):
    s = Σ x y / Σ x² (0 for a black image)."""
    x = np.asarray(image, dtype=np.float64)[mask]
    y = np.asarray(reference, dtype=np.float64)[mask]
    xx = float((x * x).sum())
    return float((x * y).sum()) / xx if xx > 0 else 0.0


if __name__ == "__main__":
    _jobs, _frames = pickle.loads(Path(sys.argv[1]).read_bytes())
    Path(sys.argv[2]).write_bytes(pickle.dumps([_draw(j, _frames) for j in _jobs]))
