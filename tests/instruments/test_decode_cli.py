"""`ns1002 decode` works for every byte-level driver: its own example bytes, with junk."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ns1002_core.cli import main
from ns1002_core.registry import default_registry

BYTE_LEVEL = ["imu400cc", "gx1", "azimuth1000", "gps500", "odometer", "inclinometer",
              "nmea_log"]


@pytest.mark.parametrize("name", BYTE_LEVEL)
def test_decode_counts_records_and_skipped_bytes(name, tmp_path, capsys):
    inst = default_registry().get("instruments", name)()
    stream, recs = next(iter(inst.example(np.random.default_rng(3), 40).items()))
    enc = inst.encode(stream, recs)
    junk = b"\x00junk\xff\r\n"
    (tmp_path / "dump.bin").write_bytes(junk + enc.data)
    assert main(["decode", name, str(tmp_path / "dump.bin"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["bytes"] == len(junk) + len(enc.data)
    assert rep["streams"][stream]["records"] == len(enc.ends), rep
    assert rep["counters"]["bytes_skipped"] >= 5
    assert main(["decode", name, str(tmp_path / "dump.bin"), "--csv",
                 str(tmp_path / "out.csv")]) == 0
    assert "wrote" in capsys.readouterr().out
