"""The dataset registry: every real volume dataset's prepared file, its public upstream files,
their SHA-256s and licences (:data:`DATASETS`), and the environment variables that say where
datasets are looked for. Pure data; :mod:`scenes.data` locates, fetches and converts them.
"""

from __future__ import annotations

from dataclasses import dataclass

from .readers import OPENVDB_PYTHON_ENV

DATA_ENV = "VOLUMELIGHT_DATA"  # folder of prepared files, looked in first
CACHE_ENV = "VOLUMELIGHT_DATA_CACHE"  # download cache (default: pooch.os_cache)
URL_ENV = "VOLUMELIGHT_DATA_URL"  # mirror serving the prepared files by name


@dataclass(frozen=True)
class Upstream:
    """One public file a dataset is made from."""

    url: str
    sha256: str
    size: int
    path: str  # where it sits in the cache's ``upstream/NAME/`` folder (keeps vtk-js's layout)


@dataclass(frozen=True)
class Dataset:
    file: str  # the prepared file the scenes read
    sha256: str  # its SHA-256
    key: str | None  # array name inside an .npz
    shape: tuple[int, int, int]  # [z, y, x] as read, before volume.axes
    description: str
    size: int = 0  # bytes of the prepared file
    dtype: str = ""  # numpy dtype of the grid as read
    array_sha256: str = ""  # SHA-256 of that grid's C-order bytes
    licence: str = ""
    source: str = ""  # the public source, in words
    upstream: tuple[Upstream, ...] = ()
    conversion: str | None = None  # None: the upstream file is the prepared file
    note: str = ""  # what a user needs to know to get it

    @property
    def converted(self) -> bool:
        return self.conversion is not None


_NEURO = "https://github.com/neurolabusc/VolumeRenderingData/raw/master/OpenSciVis/"
_VTKJS = "https://github.com/Kitware/vtk-js/raw/master/Data/volume/LIDC2.vti/"
_AT3D = "https://github.com/CloudTomography/AT3D/raw/main/at3d/data/synthetic_cloud_fields/jpl_les/"
_OPENVDB = "https://github.com/mjurczyk/openvdb/raw/main/examples/public/assets/"
_OPENSCIVIS = (
    "repository MIT; data from volvis.org / Open SciVis datasets (research and "
    "visualisation use, acknowledge the source)"
)

DATASETS: dict[str, Dataset] = {
    "bonsai": Dataset(
        "bonsai.nii.gz",
        "8b8a817f6c6386810e15a4a2c24566e6c3a6f5ced9466a8274a11aba89b85013",
        None,
        (256, 256, 256),
        "CT of a bonsai tree (Roettger)",
        size=2617407,
        dtype="uint8",
        array_sha256="d5c346c6c7507e88ba2bb93700d1223188f0566a93956ede73ea2df9559c2e4e",
        licence=_OPENSCIVIS,
        source="GitHub neurolabusc/VolumeRenderingData, OpenSciVis/bonsai.nii.gz",
        upstream=(
            Upstream(
                _NEURO + "bonsai.nii.gz",
                "8b8a817f6c6386810e15a4a2c24566e6c3a6f5ced9466a8274a11aba89b85013",
                2617407,
                "bonsai.nii.gz",
            ),
        ),
    ),
    "engine": Dataset(
        "engine.nii.gz",
        "da3e2935e329575cfda6b50e27f7ef5f1c8262c1738c77e6ebba039415842d5e",
        None,
        (128, 256, 256),
        "industrial CT of an engine block (GE)",
        size=1365495,
        dtype="uint8",
        array_sha256="0824611d5656143ee2d6fb4ad5cec3b6f64e1736b34e66217f5375da9fb63575",
        licence=_OPENSCIVIS,
        source="GitHub neurolabusc/VolumeRenderingData, OpenSciVis/engine.nii.gz",
        upstream=(
            Upstream(
                _NEURO + "engine.nii.gz",
                "da3e2935e329575cfda6b50e27f7ef5f1c8262c1738c77e6ebba039415842d5e",
                1365495,
                "engine.nii.gz",
            ),
        ),
    ),
    "chest_ct": Dataset(
        "chest_ct_lidc2.nrrd",
        "b4779115ff2f5dd2a0963701098401a377dd970c56b12dfadea607cff631fc1d",
        None,
        (133, 256, 256),
        "thoracic CT, LIDC-IDRI (CC BY 3.0)",
        size=1461025,
        dtype="uint8",
        array_sha256="d697a46dadafc1b2e08b9c088e7e78b905c3ddfa602f397992f54cd593ec8b25",
        licence="LIDC-IDRI (The Cancer Imaging Archive), CC BY 3.0; repository BSD-3",
        source="GitHub Kitware/vtk-js, Data/volume/LIDC2.vti (a vtk-js HttpDataSet folder)",
        upstream=(
            Upstream(
                _VTKJS + "index.json",
                "edca2a4e15375a2c64cb25b0c8339e4a4042692f3ddb33745871f74db11109b4",
                1043,
                "index.json",
            ),
            Upstream(
                _VTKJS + "data/b1ad142a1ebc80f957fcdc329e876d51.gz",
                "dcfcad573a568d8a6baf606d77bec4d6e3d5c81da3a961511bdd831d947ff28f",
                1460715,
                "data/b1ad142a1ebc80f957fcdc329e876d51.gz",
            ),
        ),
        conversion="vtkjs",
        note="converted from vtk-js's index.json + gzipped raw uint8 to NRRD (values unchanged)",
    ),
    "smoke1": Dataset(
        "smoke1_density.npz",
        "0eff865bb341e018b443b293d10eb335f7e400754885316938e8897d597b0e75",
        "density",
        (112, 222, 111),
        "OpenVDB smoke1 density (CC BY-SA)",
        size=2716673,
        dtype="float32",
        array_sha256="d169b485322974f559e87f4b39fb2b0b76c4e9b564fe3a7055528faad0dcef4b",
        licence="openvdb.org sample models, CC BY-SA",
        source="GitHub mjurczyk/openvdb, examples/public/assets/smoke.vdb",
        upstream=(
            Upstream(
                _OPENVDB + "smoke.vdb",
                "09e5727dab14d1ef46532b9b731a8d2de4c1de333a97c443516fd8ae8ca8c03b",
                2511715,
                "smoke.vdb",
            ),
        ),
        conversion="openvdb",
        note="converted from OpenVDB by OpenVDB's own Python module, run in a Python that has "
        "it (Debian's python3-openvdb: /usr/bin/python3, or "
        f"${OPENVDB_PYTHON_ENV}); no PyPI package reads it on Python 3.11 "
        "(pyopenvdb: no wheel; tinyvdb 0.9.0 reads 2 % of its voxels); without one, "
        f"fetch the prepared .npz from a mirror (${URL_ENV})",
    ),
    "cumulus": Dataset(
        "rico_cumulus_lwc.npz",
        "e6247b5bbe26c712318bd1c2e59d6ffa513ddec05c782878d1f0956eb3229e44",
        "lwc",
        (39, 106, 122),
        "RICO trade-wind cumulus LWC, g/m³ (JPL LES)",
        size=69911,
        dtype="float32",
        array_sha256="6420810143ccbf65c8fc6decb394a27d02f6e6698ccb5f908e69efe99373253f",
        licence="repository GPL-3.0",
        source="GitHub CloudTomography/AT3D, "
        "at3d/data/synthetic_cloud_fields/jpl_les/rico122x106x39.txt",
        upstream=(
            Upstream(
                _AT3D + "rico122x106x39.txt",
                "117e39a633aa0df9ade71312b5bfa3d83e39f78811f46ce331a5172585e8d8d7",
                377303,
                "rico122x106x39.txt",
            ),
        ),
        conversion="at3d",
        note="converted from AT3D's sparse text (i,j,k,lwc,reff rows) to a dense .npz",
    ),
}
