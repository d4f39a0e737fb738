"""A fuzzed command line: valid artifacts mutated the ways files get damaged or edited (truncated,
bytes flipped, JSON fields deleted or retyped, HDF5 attributes changed, CSV rows shuffled, columns
poisoned with NaN), each given to a command. Only exit 0, 1, 2 or 3 may come out (never 4, the
internal-error code, and never a traceback); no temporary or partial file is left; the inputs are
never modified; no Python warning is raised. ``SYSDIAG_FUZZ_EXAMPLES`` sets the number of cases
(default: a CI-sized run).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sysdiag.cli.main import run

EXAMPLES = int(os.environ.get("SYSDIAG_FUZZ_EXAMPLES", "300"))
ALLOWED_CODES = {0, 1, 2, 3}
N_SAMPLES = 1200
TS = 0.002


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """A raw CSV recording, its datasets (CSV and HDF5) and an OE model of them."""
    folder = tmp_path_factory.mktemp("fuzzbase")
    rng = np.random.default_rng(11)
    u = rng.standard_normal(N_SAMPLES)
    y = np.zeros(N_SAMPLES)
    for k in range(2, N_SAMPLES):
        y[k] = 1.5 * y[k - 1] - 0.7 * y[k - 2] + 0.5 * u[k - 1]
    y += 0.02 * rng.standard_normal(N_SAMPLES)
    rows = ["time_s,force_N,disp_m"] + [
        f"{TS * k:.4f},{u[k]:.6f},{y[k]:.6f}" for k in range(N_SAMPLES)
    ]
    (folder / "raw.csv").write_text("\n".join(rows) + "\n")
    common = ["--input", "force_N", "--output", "disp_m", "-q"]
    for name in ("data.csv", "data.h5"):
        assert (
            run(["acquire", "--from", str(folder / "raw.csv"), *common, "-o", str(folder / name)])
            == 0
        )
    oe = ["--structure", "oe", "--nb", "2", "--nf", "2", "--nk", "1"]
    assert (
        run(["identify", str(folder / "data.h5"), *oe, "-o", str(folder / "model.json"), "-q"]) == 0
    )
    return folder


# -- mutations -----------------------------------------------------------------------------------
def _truncate(path: Path, data) -> None:
    raw = path.read_bytes()
    path.write_bytes(raw[: data.draw(st.integers(0, max(len(raw) - 1, 0)))])


def _flip_bytes(path: Path, data) -> None:
    raw = bytearray(path.read_bytes())
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] ^= data.draw(st.integers(1, 255))
    path.write_bytes(bytes(raw))


def _json_paths(obj, prefix=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield (*prefix, k)
            yield from _json_paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:4]):
            yield (*prefix, i)
            yield from _json_paths(v, (*prefix, i))


def _json_edit(path: Path, data) -> None:
    payload = json.loads(path.read_text())
    paths = list(_json_paths(payload))
    where = data.draw(st.sampled_from(paths))
    node = payload
    for key in where[:-1]:
        node = node[key]
    action = data.draw(st.sampled_from(["delete", "retype"]))
    if action == "delete" and isinstance(node, dict):
        del node[where[-1]]
    else:
        node[where[-1]] = data.draw(
            st.sampled_from(["text", None, [], {}, -1, 0, 1e308, True, [1, "a"], "1"])
        )
    path.write_text(json.dumps(payload))


def _hdf5_edit(path: Path, data) -> None:
    with h5py.File(path, "r+") as f:
        action = data.draw(st.sampled_from(["attr", "delete", "poison", "reshape"]))
        if action == "attr":
            key = data.draw(st.sampled_from(sorted(f.attrs.keys())))
            f.attrs[key] = data.draw(st.sampled_from(["{", "", "-1", "nan", "[]", '{"a": 1}']))
        elif action == "delete":
            del f[data.draw(st.sampled_from(["time", "u", "y"]))]
        elif action == "poison":
            name = data.draw(st.sampled_from(["time", "u", "y"]))
            arr = f[name][()]
            arr.reshape(-1)[data.draw(st.integers(0, arr.size - 1))] = np.nan
            f[name][...] = arr
        else:
            name = data.draw(st.sampled_from(["u", "y"]))
            arr = f[name][()]
            del f[name]
            f.create_dataset(name, data=arr[: data.draw(st.integers(0, arr.shape[0]))])


def _csv_edit(path: Path, data) -> None:
    lines = path.read_text().splitlines()
    body = [i for i, line in enumerate(lines) if line and not line.startswith("#")][1:]
    action = data.draw(st.sampled_from(["shuffle", "nan", "drop_column", "text"]))
    if action == "shuffle":
        picked = data.draw(st.lists(st.sampled_from(body), min_size=2, max_size=6, unique=True))
        texts = [lines[i] for i in picked]
        for i, text in zip(picked, texts[1:] + texts[:1], strict=True):
            lines[i] = text
    else:
        col = data.draw(st.integers(0, 2))
        for i in data.draw(st.lists(st.sampled_from(body), min_size=1, max_size=5)):
            cells = lines[i].split(",")
            if action == "drop_column" and len(cells) > 1:
                del cells[col % len(cells)]
            elif col < len(cells):
                cells[col] = "nan" if action == "nan" else "x1"
            lines[i] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")


MUTATIONS = {
    "raw.csv": [_truncate, _flip_bytes, _csv_edit],
    "data.csv": [_truncate, _flip_bytes, _csv_edit],
    "data.h5": [_truncate, _flip_bytes, _hdf5_edit],
    "model.json": [_truncate, _flip_bytes, _json_edit, _json_edit],
}

#: Files a command writes beside its -o output.
COMPANIONS = {"frf.csv": {"frf_data.csv"}}

# Each command reads the files named in braces; the mutated one is swapped in.
COMMANDS = [
    ("raw.csv", ["acquire", "--from", "{raw.csv}", "--input", "force_N", "--output", "disp_m",
                 "-o", "out.h5"]),
    ("data.csv", ["identify", "{data.csv}", "--structure", "arx", "-o", "m.json"]),
    ("data.h5", ["identify", "{data.h5}", "--structure", "oe", "--nb", "2", "--nf", "2", "-o",
                 "m.json"]),
    ("model.json", ["bode", "{model.json}", "-o", "frf.csv"]),
    ("data.h5", ["bode", "{model.json}", "--data", "{data.h5}", "-o", "frf.csv"]),
    ("model.json", ["extract-params", "{model.json}", "--template", "modal", "-o", "p.json"]),
    ("data.csv", ["validate", "{model.json}", "{data.csv}", "-o", "v.json"]),
    ("model.json", ["validate", "{model.json}", "{data.h5}", "-o", "v.json"]),
    ("data.h5", ["diagnose", "--baseline", "{model.json}", "{data.h5}", "-o", "d.json"]),
    ("model.json", ["diagnose", "--baseline", "{model.json}", "{data.csv}", "-o", "d.json"]),
]  # fmt: skip


@settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_damaged_artifacts_never_crash_a_command(base, capsys, data):
    target, template = data.draw(st.sampled_from(COMMANDS))
    mutate = data.draw(st.sampled_from(MUTATIONS[target]))
    work = Path(tempfile.mkdtemp(prefix="fuzz-"))
    try:
        names = {part[1:-1] for part in template if part.startswith("{")}
        for name in names:
            shutil.copy(base / name, work / name)
        mutate(work / target, data)
        before = {name: _sha(work / name) for name in names}
        args = [str(work / p[1:-1]) if p.startswith("{") else p for p in template]
        outputs = {template[i + 1] for i, p in enumerate(template) if p == "-o"}
        args = [str(work / a) if a in outputs else a for a in args]
        capsys.readouterr()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            code = run([*args, "-q"])
        err = capsys.readouterr().err
        leaked = [f"{w.category.__name__}: {w.message}" for w in caught]
        assert not leaked, f"{mutate.__name__} on {target}: warnings reach stderr: {leaked}"
        assert code in ALLOWED_CODES, f"{mutate.__name__} on {target}: exit {code}: {err}"
        assert "Traceback" not in err
        expected = outputs.union(*(COMPANIONS.get(o, set()) for o in outputs))
        left = {p.name for p in work.iterdir()} - names - expected
        assert left == set(), f"left behind: {left}"
        assert {name: _sha(work / name) for name in names} == before
    finally:
        shutil.rmtree(work, ignore_errors=True)
