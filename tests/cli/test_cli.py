"""The command line, through the installed ``coddyac`` console script."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coddyac_batch.testing.sample import sample_animation

COMMAND = Path(sys.executable).parent / "coddyac"


def run(*args, cwd=None):
    proc = subprocess.run([str(COMMAND), *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=600)
    return proc


def max_error(archive) -> float:
    """The archive's stored max error (its header's error record, as ``inspect --json`` shows it)."""
    proc = run("inspect", archive, "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)["max_error"]


def assert_within(decoded, original, bound: float) -> None:
    """Every decoded vertex within ``bound`` (Euclidean) of the input's, shapes equal."""
    decoded, original = np.asarray(decoded, np.float64), np.asarray(original, np.float64)
    assert decoded.shape == original.shape
    distance = np.sqrt(((decoded - original) ** 2).sum(axis=-1)).max()
    assert distance <= bound * (1 + 1e-6), (distance, bound)


def triangle_set(faces) -> list:
    """Triangles as a sorted list, each from its smallest corner in its orientation: the same
    mesh whatever order the triangles are listed in."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    turn = (np.argmin(f, axis=1)[:, None] + np.arange(3)) % 3
    return sorted(map(tuple, np.take_along_axis(f, turn, axis=1).tolist()))


def read_obj(path) -> tuple:
    """(vertices (V, 3), faces (T, 3) from 0) of an OBJ of ``v`` and ``f`` lines, parsed here."""
    vertices, faces = [], []
    for line in Path(path).read_text().splitlines():
        words = line.split()
        if words and words[0] == "v":
            vertices.append([float(w) for w in words[1:4]])
        elif words and words[0] == "f":
            faces.append([int(w.split("/")[0]) - 1 for w in words[1:]])
    return np.array(vertices), np.array(faces)


def read_ply(path) -> tuple:
    """(vertices, faces) of a binary little-endian PLY of float x y z and uchar-counted int
    triangles, parsed here."""
    data = Path(path).read_bytes()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode().splitlines()
    assert "format binary_little_endian 1.0" in header and "property list uchar int vertex_indices" in header
    counts = {w[1]: int(w[2]) for w in (line.split() for line in header) if w[0] == "element"}
    assert header.count("property float x") == 1 and [h for h in header if h.startswith("property")][:3] == [
        "property float x", "property float y", "property float z"]
    vertices = np.frombuffer(data, "<f4", 3 * counts["vertex"], end).reshape(-1, 3)
    rows = np.frombuffer(data, np.dtype([("n", "u1"), ("corners", "<i4", 3)]), counts["face"],
                         end + vertices.nbytes)
    assert (rows["n"] == 3).all() and end + vertices.nbytes + rows.nbytes == len(data)
    return vertices, rows["corners"]


def read_mdd(path) -> np.ndarray:
    """The frames (F, V, 3) of an .mdd point cache, parsed here: big-endian frame and point
    counts (>2i), F times (>f4), then F x V x 3 coordinates (>f4)."""
    data = Path(path).read_bytes()
    frames, points = np.frombuffer(data, ">i4", 2)
    assert len(data) == 8 + 4 * frames + 12 * frames * points, (len(data), frames, points)
    return np.frombuffer(data, ">f4", 3 * frames * points, 8 + 4 * frames).reshape(frames, points, 3)


def assert_clean_error(proc, *fragments):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


@pytest.fixture(scope="module")
def sample_npz(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "sample.npz"
    v, f = sample_animation(16)
    np.savez(path, vertices=v, faces=f)
    return path


@pytest.fixture(scope="module")
def archive(sample_npz):
    out = sample_npz.parent / "sample.zarr"
    proc = run("compress", sample_npz, out, "--target-kg", "1.0")
    assert proc.returncode == 0, proc.stderr
    return out


def test_compress_reports_and_inspect_json_has_every_field(archive):
    proc = run("inspect", archive, "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    for key in ("format_version", "profile", "frames", "vertices", "triangles", "basis_size", "step",
                "bits", "bpvf", "kg", "mse", "max_error"):
        assert key in info
    assert set(info["bits"]) == {"basis", "mean", "residuals", "connectivity", "order", "other"}
    assert info["kg"] <= 1.0
    on_disk = sum(p.stat().st_size for p in archive.rglob("*") if p.is_file())
    assert info["bpvf"] == pytest.approx(8 * on_disk / (info["vertices"] * info["frames"]))
    table = run("inspect", archive)
    assert table.returncode == 0 and "bpvf" in table.stdout and "residuals" in table.stdout


def test_decompress_npz_and_frame_directories(archive, sample_npz, tmp_path):
    v, f = sample_animation(16)
    out = tmp_path / "back.npz"
    proc = run("decompress", archive, out)
    assert proc.returncode == 0, proc.stderr
    bound = max_error(archive)
    with np.load(out) as d:
        assert_within(d["vertices"], v, bound)
        assert triangle_set(d["faces"]) == triangle_set(f)
    for fmt, read in (("obj", read_obj), ("ply", read_ply)):
        frames = tmp_path / f"frames_{fmt}"
        proc = run("decompress", archive, frames, "--format", fmt)
        assert proc.returncode == 0, proc.stderr
        files = sorted(frames.glob(f"*.{fmt}"))
        assert len(files) == 16
        for k, file in enumerate(files):  # frame k in the k-th file by name
            vertices, faces = read(file)
            assert_within(vertices, v[k], bound)
            assert triangle_set(faces) == triangle_set(f), file.name
    # a directory of frames is a valid input too
    proc = run("compress", tmp_path / "frames_obj", tmp_path / "again.zarr")
    assert proc.returncode == 0, proc.stderr


def numpy_errors(original, decoded) -> dict:
    """KG = 100 ||A - A'||_F / ||A - E(A)||_F (E(A): each frame's centroid repeated over its
    vertices), MSE and max error, computed here from the arrays, not by the library."""
    a, d = np.asarray(original, np.float64), np.asarray(decoded, np.float64)
    centroids = a.mean(axis=1, keepdims=True)
    return {"kg": 100 * np.linalg.norm(a - d) / np.linalg.norm(a - centroids),
            "mse": float(np.mean((a - d) ** 2)),
            "max_error": float(np.sqrt(((a - d) ** 2).sum(axis=2)).max())}


@pytest.mark.parametrize("target", [0.25, 1.0, 4.0])
def test_the_decoded_files_meet_the_target_kg(archive, sample_npz, tmp_path, target):
    """compress --target-kg E, then decompress, through the real command: the KG of the decoded
    file, computed here, is within E, and inspect reports the error the file really has."""
    if target == 1.0:
        compressed = archive  # the module's archive is compressed with --target-kg 1.0
    else:
        compressed = tmp_path / "a.zarr"
        proc = run("compress", sample_npz, compressed, "--target-kg", target, "--quiet")
        assert proc.returncode == 0, proc.stderr
    info = json.loads(run("inspect", compressed, "--json").stdout)
    proc = run("decompress", compressed, tmp_path / "back.npz", "--quiet")
    assert proc.returncode == 0, proc.stderr
    with np.load(sample_npz) as original, np.load(tmp_path / "back.npz") as decoded:
        measured = numpy_errors(original["vertices"], decoded["vertices"])
    assert 0 < measured["kg"] <= target
    for key in ("kg", "mse", "max_error"):
        assert measured[key] == pytest.approx(info[key], rel=1e-4), key


def test_existing_output_is_refused_unless_overwrite(archive, sample_npz):
    before = sorted(p.name for p in archive.rglob("*"))
    assert_clean_error(run("compress", sample_npz, archive), str(archive), "exists")
    assert sorted(p.name for p in archive.rglob("*")) == before
    assert run("compress", sample_npz, archive, "--overwrite", "--target-kg", "1.0").returncode == 0


def test_bad_inputs_exit_2_with_one_line(tmp_path):
    assert_clean_error(run("compress", tmp_path / "nope.npz", tmp_path / "o.zarr"), "nope.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    assert_clean_error(run("compress", bad, tmp_path / "o.zarr"), "bad.npz")
    v, f = sample_animation(4)
    nan = v.copy()
    nan[2, 17, 1] = np.nan
    np.savez(tmp_path / "nan.npz", vertices=nan, faces=f)
    assert_clean_error(run("compress", tmp_path / "nan.npz", tmp_path / "o.zarr"), "frame 2", "vertex 17")
    out_of_range = f.copy()
    out_of_range[5, 0] = v.shape[1] + 3
    np.savez(tmp_path / "oor.npz", vertices=v, faces=out_of_range)
    assert_clean_error(run("compress", tmp_path / "oor.npz", tmp_path / "o.zarr"), "face 5")
    np.savez(tmp_path / "quads.npz", vertices=v, faces=np.zeros((3, 4), np.int32))
    assert_clean_error(run("compress", tmp_path / "quads.npz", tmp_path / "o.zarr"), "faces")
    np.savez(tmp_path / "nofaces.npz", vertices=v)
    assert_clean_error(run("compress", tmp_path / "nofaces.npz", tmp_path / "o.zarr"), "faces")
    np.savez(tmp_path / "empty.npz", vertices=np.zeros((3, 0, 3), np.float32), faces=np.zeros((0, 3), np.int32))
    assert_clean_error(run("compress", tmp_path / "empty.npz", tmp_path / "o.zarr"), "empty.npz")
    assert not (tmp_path / "o.zarr").exists()
    assert_clean_error(run("decompress", tmp_path / "missing.zarr", tmp_path / "x.npz"), "missing.zarr")
    assert_clean_error(run("inspect", tmp_path), str(tmp_path))


def test_frame_directory_with_a_different_frame_names_it(tmp_path):
    import trimesh
    v, f = sample_animation(3)
    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(3):
        verts = v[i] if i != 2 else v[i][:-5]
        faces = f if i != 2 else f[:10]
        trimesh.Trimesh(verts, faces, process=False).export(frames / f"frame_{i}.obj")
    assert_clean_error(run("compress", frames, tmp_path / "o.zarr"), "frame_2")


def test_usage_errors_exit_2():
    assert run("compress").returncode == 2
    assert run("compress", "a", "b", "--step", "-1").returncode == 2
    assert run("compress", "a", "b", "--profile", "nope").returncode == 2


def test_patch_vertices_sets_the_patches_and_the_old_spelling_names_the_new(sample_npz, tmp_path):
    proc = run("compress", sample_npz, tmp_path / "a.zarr", "--patch-vertices", "300", "--quiet")
    assert proc.returncode == 0, proc.stderr
    header = json.loads((tmp_path / "a.zarr" / "zarr.json").read_text())["attributes"]["coddyac"]
    assert header["chunk_vertices"] == 300 and header["patches"] > 1
    # "chunk" means a zarr chunk only: the option's first spelling is refused, naming the new one.
    proc = run("compress", sample_npz, tmp_path / "b.zarr", "--chunk-vertices", "300")
    assert proc.returncode == 2 and not (tmp_path / "b.zarr").exists()
    assert proc.stderr.strip().splitlines() == [
        "coddyac: error: --chunk-vertices is now spelled --patch-vertices (the most vertices per coded patch)"]


def test_standalone_patches_through_the_command(tmp_path):
    """``--patch-meshes-from``: a point cache with an OBJ faces mesh coded as standalone patches
    (format version 11), decoded to a point cache (which never gathers the faces) and to an
    .npz (which does), both within the archive's error; a value below 1 is a usage error."""
    from coddyac_batch.io import write_pc2
    v, f = sample_animation(16)
    write_pc2(tmp_path / "anim.pc2", v)
    obj = "".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in v[0]) + "".join(f"f {a + 1} {b + 1} {c + 1}\n"
                                                                             for a, b, c in f)
    (tmp_path / "mesh.obj").write_text(obj)
    archive = tmp_path / "a.zarr"
    proc = run("compress", tmp_path / "anim.pc2", archive, "--faces", tmp_path / "mesh.obj", "--patch-vertices",
               "300", "--patch-meshes-from", "1", "--quiet")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(run("inspect", archive, "--json").stdout)
    assert info["format_version"] == 11 and info["patches"] == -(-v.shape[1] // 300)
    proc = run("decompress", archive, tmp_path / "back.pc2")
    assert proc.returncode == 0, proc.stderr
    assert f"{len(f)} triangles" in proc.stdout + proc.stderr
    from coddyac_batch.io import open_source
    with open_source(tmp_path / "back.pc2", faces=f) as back:
        assert_within(back.read(0, back.n_vertices), v, max_error(archive))
    assert run("decompress", archive, tmp_path / "back.npz", "--quiet").returncode == 0
    with np.load(tmp_path / "back.npz") as d:
        assert triangle_set(d["faces"]) == triangle_set(f)
        assert_within(d["vertices"], v, max_error(archive))
    assert run("compress", tmp_path / "anim.pc2", tmp_path / "b.zarr", "--faces", tmp_path / "mesh.obj",
               "--patch-meshes-from", "0").returncode == 2


def test_decompress_a_frame_range(archive, tmp_path):
    out, full = tmp_path / "some.npz", tmp_path / "all.npz"
    proc = run("decompress", archive, out, "--frames", "2:5")
    assert proc.returncode == 0, proc.stderr
    assert run("decompress", archive, full, "--quiet").returncode == 0
    v, _ = sample_animation(16)
    with np.load(out) as some, np.load(full) as every:
        assert np.array_equal(some["vertices"], every["vertices"][2:5])
        assert np.array_equal(some["faces"], every["faces"])
        assert_within(some["vertices"], v[2:5], max_error(archive))
    assert_clean_error(run("decompress", archive, tmp_path / "bad.npz", "--frames", "5:99"), "frames 5:99")
    assert run("decompress", archive, tmp_path / "bad.npz", "--frames", "x").returncode == 2


def test_ingest_point_caches_and_inspect_the_store(sample_npz, tmp_path):
    import trimesh

    from coddyac_batch.io import write_pc2
    v, f = sample_animation(16)
    write_pc2(tmp_path / "anim.pc2", v)
    trimesh.Trimesh(v[0], f, process=False).export(tmp_path / "mesh.ply")
    store = tmp_path / "anim.zarr"
    proc = run("ingest", tmp_path / "anim.pc2", store, "--faces", tmp_path / "mesh.ply", "--chunk-vertices", "500")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(run("inspect", store, "--json").stdout)
    assert info["kind"] == "trajectory store" and info["vertices"] == v.shape[1] and info["chunk_vertices"] == 500
    assert run("compress", store, tmp_path / "a.zarr", "--workers", "2").returncode == 0
    assert run("compress", tmp_path / "anim.pc2", tmp_path / "b.zarr", "--faces", tmp_path / "mesh.ply").returncode == 0
    assert_clean_error(run("compress", tmp_path / "anim.pc2", tmp_path / "c.zarr"), "anim.pc2")
    out = tmp_path / "back.mdd"
    assert run("decompress", tmp_path / "a.zarr", out).returncode == 0
    assert_within(read_mdd(out), v, max_error(tmp_path / "a.zarr"))


def test_bit_and_error_targets_through_the_command(sample_npz, tmp_path):
    out = tmp_path / "bits.zarr"
    proc = run("compress", sample_npz, out, "--target-bpvf", "3", "--quiet")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(run("inspect", out, "--json").stdout)
    assert info["target"] == {"bpvf": 3.0}
    assert abs(info["bpvf"] - 3.0) <= 0.09
    assert "bpvf <= 3" in run("inspect", out).stdout
    # --max-error, measured on what decompress writes, not on what the encoder reports.
    bounded, decoded = tmp_path / "bounded.zarr", tmp_path / "decoded.npz"
    proc = run("compress", sample_npz, bounded, "--max-error", "0.002", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert run("decompress", bounded, decoded, "--quiet").returncode == 0
    with np.load(sample_npz) as original, np.load(decoded) as back:
        distance = np.sqrt(((back["vertices"].astype(np.float64) - original["vertices"]) ** 2).sum(axis=2))
    assert distance.max() <= 0.002
    assert "KG <= 0.5, max error <= 0.002" in run("inspect", bounded).stdout


@pytest.mark.parametrize("options, fragment", [
    (["--target-bpvf", "1", "--step", "0.1"], "fixed step"),
    (["--target-bpvf", "1", "--max-error", "0.1"], "max error"),
    (["--max-error", "0.1", "--step", "0.1"], "fixed step"),
    (["--target-bpvf", "0.001"], "too few"),
])
def test_contradicting_or_impossible_targets_are_one_line_errors(sample_npz, tmp_path, options, fragment):
    proc = run("compress", sample_npz, tmp_path / "a.zarr", *options, "--quiet")
    assert_clean_error(proc, fragment)
    assert not (tmp_path / "a.zarr").exists()


def test_cells_are_listed_by_inspect_and_max_cells_1_keeps_one_basis(tmp_path):
    golden = Path(__file__).resolve().parents[1] / "fixtures" / "v7" / "cells.zarr"
    table = run("inspect", golden)
    assert table.returncode == 0, table.stderr
    assert "2 cells" in table.stdout and "cell 1" in table.stdout
    src = tmp_path / "two.npz"
    from tests.fixtures.regenerate import _two_motions_mesh
    vertices, faces = _two_motions_mesh()
    np.savez(src, vertices=vertices, faces=faces)
    for cells, expected in (("16", 2), ("1", 1)):
        out = tmp_path / f"max{cells}.zarr"
        proc = run("compress", src, out, "--target-kg", "0.3", "--max-cells", cells, "--json")
        assert proc.returncode == 0, proc.stderr
        assert len(json.loads(proc.stdout)["cells"]) == expected
    refused = run("compress", src, tmp_path / "bad.zarr", "--max-cells", "0")
    assert refused.returncode == 2 and "--max-cells: must be at least 1" in refused.stderr.splitlines()[-1]


def test_a_long_sequence_compresses_in_segments_through_the_command(tmp_path):
    """--segment-frames: two segments with bases of their own, shown by inspect; frames across
    their border decompress; the paper profile refuses segments in one line, exit 2."""
    v, f = sample_animation(40)
    source = tmp_path / "long.npz"
    np.savez(source, vertices=v, faces=f)
    archive = tmp_path / "long.zarr"
    proc = run("compress", source, archive, "--segment-frames", "24", "--json")
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["format_version"] == 8 and [s["first"] for s in info["segments"]] == [0, 16]
    shown = run("inspect", archive)
    assert "segment 1" in shown.stdout and "frames 16-39" in shown.stdout, shown.stdout
    out, full = tmp_path / "part.npz", tmp_path / "all.npz"
    assert run("decompress", archive, out, "--frames", "10:30").returncode == 0
    assert run("decompress", archive, full, "--quiet").returncode == 0
    with np.load(out) as part, np.load(full) as every:
        assert np.array_equal(part["vertices"], every["vertices"][10:30])
        assert_within(every["vertices"], v, max_error(archive))
        assert_within(part["vertices"], v[10:30], max_error(archive))
    assert_clean_error(run("compress", source, tmp_path / "p.zarr", "--profile", "paper", "--segment-frames", "24"),
                       "long.npz", "--segment-frames 40")
    assert_clean_error(run("compress", source, tmp_path / "q.zarr", "--segment-frames", "5"), "segment frames")


def test_version_and_help_name_what_the_tool_is_and_writes():
    from importlib.metadata import version
    proc = run("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"coddyac {version('coddyac-batch')}", proc
    # Every output kind decompress writes is in its help, and in the top-level line about it.
    decompress_help = " ".join(run("decompress", "--help").stdout.split())
    top_help = " ".join(run("--help").stdout.split())
    for kind in (".npz", ".pc2", ".mdd", ".zarr", ".usd", ".usdc", ".glb", ".gltf", "OBJ", "PLY"):
        assert kind in decompress_help, kind
    for kind in (".npz", "point cache", "store", "USD", "glTF", "frame directory"):
        assert kind in top_help, kind
