"""The documentation's promises: every hook documented, the plugin guide's code works."""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import numpy as np

from ns1002_core import hookspecs
from ns1002_core.testing import check_instrument

DOCS = Path(__file__).resolve().parents[2] / "docs"


def python_blocks(name: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", (DOCS / name).read_text(), re.DOTALL)


def test_every_hook_is_documented():
    guide = (DOCS / "plugin-guide.md").read_text()
    hooks = [n for n, f in vars(hookspecs).items() if n.startswith("ns1002_") and callable(f)]
    assert len(hooks) >= 6
    for name in hooks:
        doc = inspect.getdoc(getattr(hookspecs, name)) or ""
        assert "Called" in doc and "Returns" in doc, (
            f"{name}: say when it is called and what it returns")
        assert name in guide, f"{name} is not in docs/plugin-guide.md"


def test_plugin_guide_driver_passes_the_conformance_checker():
    namespace: dict = {}
    exec(python_blocks("plugin-guide.md")[0], namespace)  # the complete driver example
    odobox = namespace["OdoBox"]
    odobox.name = "odobox"
    check_instrument(odobox, checksummed=False)
    dec = odobox().decoder()
    out = dec.feed(b"junkODO,1500,100\r\nODO,25")
    np.testing.assert_allclose(out["distance"]["distance_m"], [1.5])
    out = dec.feed(b"00,200\r\n")
    np.testing.assert_allclose(out["distance"]["distance_m"], [2.5])
    assert dec.counters.bytes_skipped == 4


def test_plugin_guide_source_example_runs():
    from ns1002_core import Context, Site, StreamInput
    from ns1002_core.interfaces import Mounting
    from ns1002_core.streams import Column, StreamSpec

    namespace: dict = {"np": np}
    exec(python_blocks("plugin-guide.md")[2], namespace)
    spec = StreamSpec("distance", "distance", (Column("distance_m", "float64", "m"),))
    recs = {"distance_m": np.array([0.0, 1.0, 2.0]), "t_s": np.array([0.0, 1.0, 2.0])}
    ctx = Context(inputs={"distance": [StreamInput("o.distance", spec, recs, Mounting(), "x")]},
                  site=Site("local", (10.0, 20.0, 0.0), start_heading_rad=np.pi / 2))
    tr = namespace["Straight"]().compute(ctx)
    np.testing.assert_allclose(tr.enu_m[-1], [12.0, 20.0, 0.0], atol=1e-12)


def test_api_example_runs(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(python_blocks("api.md")[0], {})
    out = capsys.readouterr().out
    assert re.search(r"\((\d+),\) \(\1, 3\) \(\1, 3, 3\)", out), out  # t_s, enu_m, cov
    assert "end sigma E/N [m]:" in out and "route.png" in out
