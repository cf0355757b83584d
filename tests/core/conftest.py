from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import numpy as np
import pytest

import ns1002_core.registry as registry_mod

HERE = Path(__file__).parent

ENTRY_POINTS = """\
[ns1002.instruments]
counter = ns1002_fake_plugins:Counter

[ns1002.positioning]
northward = ns1002_fake_plugins:Northward

[ns1002.filters]
mean = ns1002_fake_plugins:Mean

[ns1002.presenters]
textfile = ns1002_fake_plugins:TextFile

[ns1002.calibration]
zero_bias = ns1002_fake_plugins:ZeroBias
"""


def make_dist(root: Path, name: str, entry_points: str, module: str | None = None,
              module_text: str | None = None) -> None:
    """A throwaway installed distribution: NAME-1.0.dist-info with entry_points.txt."""
    info = root / f"{name}-1.0.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(entry_points)
    if module and module_text is not None:
        (root / f"{module}.py").write_text(module_text)


@pytest.fixture
def fresh_registry(monkeypatch):
    """Every test gets its own discovery (the default registry is rebuilt)."""
    monkeypatch.setattr(registry_mod, "_default", None)
    yield
    registry_mod._default = None


@pytest.fixture
def fake_dist(tmp_path, monkeypatch, fresh_registry):
    """The fake plugins installed as the distribution ``ns1002-fake-plugins``."""
    root = tmp_path / "site"
    root.mkdir()
    shutil.copy(HERE / "fake_plugins.py", root / "ns1002_fake_plugins.py")
    make_dist(root, "ns1002_fake_plugins", ENTRY_POINTS)
    monkeypatch.syspath_prepend(str(root))
    return root


SPEC = textwrap.dedent("""\
    version = 1

    [session]
    name = "test"
    input = "session.h5"

    [site]
    crs = "EPSG:25832"
    start_e_m = 550000.0
    start_n_m = 6300000.0

    [instruments.odo]
    plugin = "counter"
    serial = { baudrate = 9600 }
    mounting = { rotation_deg = [0, 0, 180] }

    [calibration.still]
    plugin = "zero_bias"
    inputs = ["odo.distance"]
    window_s = [0, 2]

    [sources.north]
    plugin = "northward"
    inputs = ["odo.distance"]
    calibration = ["still"]
    options = { sigma_m = "1 cm" }

    [filters.avg]
    plugin = "mean"
    inputs = ["north"]

    [presenters.text]
    plugin = "textfile"
    """)


def write_counter_session(path: Path, n: int = 100, *, bare: bool = False) -> np.ndarray:
    """A session holding only /raw/odo (and /session unless bare), written with plain h5py.

    The device moves 0.1 m per record at 10 Hz; chunks of 3 records arrive with 5-25 ms of
    latency on a host clock 50 ppm fast. Returns the true distances.
    """
    import h5py

    from tests.core.fake_plugins import Counter

    rng = np.random.default_rng(1)
    seq = np.arange(n, dtype=np.uint16)
    dist = np.round(seq * 0.1, 2)
    enc = Counter().encode("distance", {"distance_m": dist, "seq": seq})
    ends = enc.ends[2::3]
    if len(ends) == 0 or ends[-1] != len(enc.data):
        ends = np.append(ends, len(enc.data))
    t_dev = (ends // 6 - 1) * 0.1
    chunk_t = 100.0 + t_dev * (1 + 50e-6) + rng.uniform(0.005, 0.025, len(ends))
    with h5py.File(path, "w") as f:
        g = f.create_group("raw/odo")
        g["bytes"] = np.frombuffer(enc.data, dtype=np.uint8)
        g["chunk_t_s"] = chunk_t
        g["chunk_end"] = ends.astype(np.int64)
        g.attrs["plugin"] = "counter"
        if not bare:
            f.create_group("session").attrs["name"] = "bare"
    return dist
