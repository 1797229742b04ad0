"""The dataset registry and `volumelight data`: fetching from a mirror or upstream (a local
HTTP server here), SHA-256 checks, conversion of upstream formats, and one-line errors."""

import dataclasses
import functools
import gzip
import hashlib
import http.server
import json
import os
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from scenes import SceneError, data, readers
from scenes.sources import read
from volumelight import cli

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "datasets"
needs_shared = pytest.mark.skipif(
    not (SHARED / "README.md").is_file(),
    reason=f"the shared datasets are not here ({SHARED}); CI has them",
)


def sha256(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def files_under(folder):
    return sorted(p.relative_to(folder).as_posix() for p in Path(folder).rglob("*") if p.is_file())


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture
def serve():
    """serve(folder) -> base URL of an HTTP server on 127.0.0.1 for that folder."""
    servers = []

    def start(folder):
        handler = functools.partial(_Quiet, directory=str(folder))
        httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=httpd.serve_forever, args=(0.05,), daemon=True).start()
        servers.append(httpd)
        return f"http://127.0.0.1:{httpd.server_address[1]}/"

    yield start
    for httpd in servers:
        httpd.shutdown()
        httpd.server_close()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty download cache, no $VOLUMELIGHT_DATA and no mirror."""
    folder = tmp_path / "cache"
    monkeypatch.setenv(data.CACHE_ENV, str(folder))
    monkeypatch.delenv(data.DATA_ENV, raising=False)
    monkeypatch.delenv(data.URL_ENV, raising=False)
    return folder


@pytest.fixture
def mirror(tmp_path):
    """A folder holding links to the shared prepared files (what a lab's mirror serves)."""
    if not (SHARED / "README.md").is_file():
        pytest.skip(f"the shared datasets are not here ({SHARED}); CI has them")
    folder = tmp_path / "mirror"
    folder.mkdir()
    for ds in data.DATASETS.values():
        (folder / ds.file).symlink_to(SHARED / ds.file)
    return folder


def run(capsys, *argv):
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def closed_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def shared_grid(name):
    ds = data.DATASETS[name]
    return data.read_prepared(SHARED / ds.file, ds)


# --------------------------------------------------------------------------------------------
# The registry


@needs_shared
@pytest.mark.parametrize("name", list(data.DATASETS))
def test_registry_records_the_shared_files(name):
    """Recorded size, SHA-256, dtype, shape and grid SHA-256 are those of the shared file."""
    ds = data.DATASETS[name]
    path = SHARED / ds.file
    assert path.stat().st_size == ds.size
    assert sha256(path) == ds.sha256
    grid = data.read_prepared(path, ds)
    assert (str(grid.dtype), grid.shape) == (ds.dtype, ds.shape)
    assert data.array_sha256(grid) == ds.array_sha256
    assert ds.licence and ds.upstream and all(u.url.startswith("https://") for u in ds.upstream)
    assert not ds.converted or ds.note
    if not ds.converted:  # the upstream file is the prepared file
        assert [u.sha256 for u in ds.upstream] == [ds.sha256]


def test_missing_dataset_is_one_line_naming_the_fetch_command(cache):
    with pytest.raises(SceneError) as err:
        read("dataset:bonsai", {}, None)
    message = str(err.value)
    assert "\n" not in message
    assert "'bonsai'" in message and "`volumelight data fetch bonsai`" in message


# --------------------------------------------------------------------------------------------
# From a mirror of the prepared files


@needs_shared
def test_fetch_from_mirror_then_list_and_load(cache, mirror, serve, monkeypatch, capsys):
    monkeypatch.setenv(data.URL_ENV, serve(mirror))
    code, before, _ = run(capsys, "data", "list")
    assert code == 0
    assert all(f"{ds.file:22s}" in before for ds in data.DATASETS.values())
    assert before.count("missing") == len(data.DATASETS)
    assert "(mirror, $VOLUMELIGHT_DATA_URL)" in before

    code, out, err = run(capsys, "data", "fetch", "cumulus", "chest_ct", "--no-progress")
    assert code == 0, err
    for name in ("cumulus", "chest_ct"):
        ds = data.DATASETS[name]
        assert sha256(cache / ds.file) == ds.sha256
        assert np.array_equal(read(f"dataset:{name}", {}, None), shared_grid(name))

    code, after, _ = run(capsys, "data", "list")
    assert after.count("missing") == len(data.DATASETS) - 2
    assert f"present (cache): {cache / 'rico_cumulus_lwc.npz'}" in after
    assert f"present (cache): {cache / 'chest_ct_lidc2.nrrd'}" in after

    # Fetching again downloads nothing; $VOLUMELIGHT_DATA is looked in before the cache.
    code, out, _ = run(capsys, "data", "fetch", "cumulus", "--no-progress")
    assert code == 0 and "already in the cache" in out
    monkeypatch.setenv(data.DATA_ENV, str(SHARED))
    assert data.dataset_path("cumulus") == SHARED / "rico_cumulus_lwc.npz"
    code, listed, _ = run(capsys, "data", "list")
    assert f"present ($VOLUMELIGHT_DATA): {SHARED / 'rico_cumulus_lwc.npz'}" in listed


@needs_shared
def test_corrupted_file_from_mirror_is_refused(cache, tmp_path, serve, monkeypatch, capsys):
    bad = tmp_path / "bad"
    bad.mkdir()
    blob = bytearray((SHARED / "rico_cumulus_lwc.npz").read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    (bad / "rico_cumulus_lwc.npz").write_bytes(bytes(blob))
    monkeypatch.setenv(data.URL_ENV, serve(bad))
    code, out, err = run(capsys, "data", "fetch", "cumulus", "--no-progress")
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("volumelight: data fetch cumulus: ")
    assert "SHA-256" in err and "Traceback" not in err
    assert files_under(cache) == []  # nothing kept, not even a temporary file


def test_no_network_is_one_line_exit_2_and_leaves_nothing(cache, monkeypatch, capsys):
    url = f"http://127.0.0.1:{closed_port()}/"
    monkeypatch.setenv(data.URL_ENV, url)
    code, out, err = run(capsys, "data", "fetch", "bonsai")
    assert code == 2
    assert err == (
        f"volumelight: data fetch bonsai: cannot download {url}bonsai.nii.gz: "
        "[Errno 111] Connection refused (the mirror $VOLUMELIGHT_DATA_URL)\n"
    )
    assert not cache.exists() or files_under(cache) == []


def test_no_network_from_the_command_line(cache, tmp_path):
    """The real process: one line on stderr, exit 2, no traceback (default progress bar on)."""
    env = {**os.environ, data.URL_ENV: f"http://127.0.0.1:{closed_port()}"}
    r = subprocess.run(
        [sys.executable, "-m", "volumelight.cli", "data", "fetch", "cumulus"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith("volumelight: data fetch cumulus: cannot download http://127.0.0.1:")


def test_fetch_needs_a_name_or_all(cache, capsys):
    code, _, err = run(capsys, "data", "fetch")
    assert code == 2 and "--all" in err and err.count("\n") == 1
    code, _, err = run(capsys, "data", "fetch", "teapot", "--no-progress")
    assert code == 2 and "unknown dataset" in err and "bonsai" in err


# --------------------------------------------------------------------------------------------
# From upstream files, converted (upstream-format files generated here from the shared data)


def _upstream_here(monkeypatch, name, folder, base_url):
    """Point dataset ``name``'s upstream URLs at ``base_url`` (files in ``folder``)."""
    ds = data.DATASETS[name]
    ups = tuple(
        dataclasses.replace(
            u,
            url=base_url + u.path,
            sha256=sha256(folder / u.path),
            size=(folder / u.path).stat().st_size,
        )
        for u in ds.upstream
    )
    monkeypatch.setitem(data.DATASETS, name, dataclasses.replace(ds, upstream=ups))


@needs_shared
def test_chest_ct_converted_from_vtkjs_dataset(cache, tmp_path, serve, monkeypatch, capsys):
    """vtk-js's LIDC2.vti layout (index.json + data/ID.gz, raw uint8, x fastest) -> the grid."""
    grid = shared_grid("chest_ct")
    nz, ny, nx = grid.shape
    up = tmp_path / "LIDC2.vti"
    (up / "data").mkdir(parents=True)
    blob_id = "b1ad142a1ebc80f957fcdc329e876d51"
    (up / "data" / f"{blob_id}.gz").write_bytes(gzip.compress(grid.tobytes(), mtime=0))
    (up / "index.json").write_text(
        json.dumps(
            {
                "origin": [0.0, 0.0, 0.0],
                "spacing": [1.40625, 1.40625, 2.5],
                "extent": [0, nx - 1, 0, ny - 1, 0, nz - 1],
                "vtkClass": "vtkImageData",
                "pointData": {
                    "vtkClass": "vtkDataSetAttributes",
                    "arrays": [
                        {
                            "data": {
                                "numberOfComponents": 1,
                                "name": "ImageScalars",
                                "vtkClass": "vtkDataArray",
                                "dataType": "Uint8Array",
                                "size": grid.size,
                                "ref": {
                                    "registration": "setScalars",
                                    "encode": "LittleEndian",
                                    "basepath": "data",
                                    "id": blob_id,
                                },
                            }
                        }
                    ],
                },
                "metadata": {"name": "LIDC2.vti"},
            },
            indent=2,
        )
    )
    _upstream_here(monkeypatch, "chest_ct", up, serve(up))

    code, out, err = run(capsys, "data", "fetch", "chest_ct", "--no-progress")
    assert code == 0, err
    assert "converted (vtkjs)" in out
    path = cache / "chest_ct_lidc2.nrrd"
    assert data.dataset_path("chest_ct") == path
    got = read("dataset:chest_ct", {}, None)
    assert got.dtype == grid.dtype and np.array_equal(got, grid)
    import nrrd

    header = nrrd.read_header(str(path))
    assert np.allclose(np.diag(header["space directions"]), [1.40625, 1.40625, 2.5])

    # The converted file is checked by its grid: a changed voxel is refused on load.
    bad = grid.copy()
    bad[60, 128, 128] ^= 1
    nrrd.write(str(path), bad, header, index_order="C", compression_level=1)
    with pytest.raises(SceneError, match="SHA-256"):
        read("dataset:chest_ct", {}, None)


def _write_at3d_text(path, lwc, spacing_km):
    """AT3D's sparse LES text, as in at3d/data/synthetic_cloud_fields/jpl_les/."""
    nz, ny, nx = lwc.shape
    dz, dy, dx = spacing_km
    levels = 0.44 + dz * np.arange(nz)
    k, j, i = np.nonzero(lwc)
    with open(path, "w") as f:
        f.write("# An isolated cumulus cloud (written by the volumelight tests)\n")
        f.write(f"{nx},{ny},{nz}      # nx,ny,nz\n")
        f.write(f"{dx:.3f},{dy:.3f}     # dx,dy [km, km]\n")
        f.write(",".join(f"{z:.3f}" for z in levels) + "   # altitude levels [km]\n")
        f.write("i,j,k,lwc,reff\n")
        for a, b, c, v in zip(i, j, k, lwc[k, j, i]):
            f.write(f"{a},{b},{c},{float(v)!r},12.500\n")


@needs_shared
def test_cumulus_converted_from_at3d_sparse_text(cache, tmp_path, serve, monkeypatch, capsys):
    ds = data.DATASETS["cumulus"]
    with np.load(SHARED / ds.file) as z:
        lwc, spacing = z["lwc"], z["spacing_km"]
    up = tmp_path / "at3d"
    up.mkdir()
    _write_at3d_text(up / "rico122x106x39.txt", lwc, spacing)
    _upstream_here(monkeypatch, "cumulus", up, serve(up))

    code, out, err = run(capsys, "data", "fetch", "cumulus", "--no-progress")
    assert code == 0, err
    assert (cache / "upstream" / "cumulus" / "rico122x106x39.txt").is_file()
    got = read("dataset:cumulus", {}, None)
    assert got.dtype == np.float32 and np.array_equal(got, lwc)
    with np.load(cache / ds.file) as z:
        assert np.allclose(z["spacing_km"], spacing, rtol=0, atol=1e-12)


def test_at3d_reader_indices_are_zero_based_i_j_k(tmp_path):
    """Row ``i, j, k`` lands at grid[k, j, i] (x = i fastest), as at3d.util.load_from_csv."""
    text = (
        "# c\n3,2,2      # nx,ny,nz\n0.020,0.020\n0.440,0.480   # levels\nx,y,z,lwc,reff\n"
        "2,1,0,0.5,10\n0,0,1,0.25,10\n"
    )
    (tmp_path / "c.txt").write_text(text)
    grid, meta = readers.read_at3d_sparse(tmp_path / "c.txt")
    want = np.zeros((2, 2, 3), np.float32)
    want[0, 1, 2], want[1, 0, 0] = 0.5, 0.25
    assert np.array_equal(grid, want)
    assert meta["spacing_km"] == pytest.approx((0.04, 0.02, 0.02))


def test_corrupted_upstream_file_is_refused_before_conversion(
    cache, tmp_path, serve, monkeypatch, capsys
):
    up = tmp_path / "at3d"
    up.mkdir()
    (up / "rico122x106x39.txt").write_text("# c\n1,1,1\n0.02,0.02\n0.44\ni,j,k,lwc,reff\n")
    ds = data.DATASETS["cumulus"]
    base = serve(up)
    monkeypatch.setitem(
        data.DATASETS,
        "cumulus",
        dataclasses.replace(
            ds, upstream=(dataclasses.replace(ds.upstream[0], url=base + "rico122x106x39.txt"),)
        ),
    )
    code, out, err = run(capsys, "data", "fetch", "cumulus", "--no-progress")
    assert code == 2 and "SHA-256" in err and err.count("\n") == 1
    assert not (cache / ds.file).exists()
    assert not [p for p in files_under(cache) if p.endswith(".txt")]


def test_smoke_without_an_openvdb_reader_says_what_to_do(cache, monkeypatch, capsys):
    monkeypatch.setattr(readers, "openvdb_python", lambda: None)
    code, out, err = run(capsys, "data", "fetch", "smoke1", "--no-progress")
    assert code == 2 and err.count("\n") == 1
    assert "python3-openvdb" in err and "VOLUMELIGHT_DATA_URL" in err
    code, listed, _ = run(capsys, "data", "list")
    assert "converter: NONE on this machine" in listed


_WRITE_VDB = """
import sys, numpy as np
import pyopenvdb as vdb
dense = np.load(sys.argv[1])  # [z, y, x]
grid = vdb.FloatGrid()
grid.copyFromArray(np.ascontiguousarray(dense.transpose(2, 1, 0)), ijk=(1, 2, 1), tolerance=0)
grid.name = "density"
grid.transform = vdb.createLinearTransform(voxelSize=float(sys.argv[3]))
vdb.write(sys.argv[2], grids=[grid])
"""


@needs_shared
def test_smoke_converted_from_openvdb(cache, tmp_path, serve, monkeypatch, capsys):
    python = readers.openvdb_python()
    if python is None:
        pytest.skip(
            "no Python with OpenVDB's module here (Debian: apt-get install python3-openvdb)"
        )
    ds = data.DATASETS["smoke1"]
    with np.load(SHARED / ds.file) as z:
        density, spacing = z["density"], z["spacing"]
    up = tmp_path / "vdb"
    up.mkdir()
    np.save(tmp_path / "smoke.npy", density)
    subprocess.run(
        [
            python,
            "-c",
            _WRITE_VDB,
            str(tmp_path / "smoke.npy"),
            str(up / "smoke.vdb"),
            repr(float(spacing[0])),
        ],
        check=True,
        capture_output=True,
        timeout=120,
    )
    _upstream_here(monkeypatch, "smoke1", up, serve(up))
    code, out, err = run(capsys, "data", "fetch", "smoke1", "--no-progress")
    assert code == 0, err
    got = read("dataset:smoke1", {}, None)
    assert np.array_equal(got, density)
    assert sha256(cache / ds.file) == ds.sha256  # np.savez_compressed reproduces the file
