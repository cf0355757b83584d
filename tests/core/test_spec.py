from __future__ import annotations

import math

import pytest

from ns1002_core.errors import SpecError
from ns1002_core.spec import check_spec, key_lines, load_spec
from tests.core.conftest import SPEC


def problems_of(tmp_path, text):
    path = tmp_path / "spec.toml"
    path.write_text(text)
    spec, problems = check_spec(path)
    return spec, [str(p) for p in problems]


def test_good_spec_loads(tmp_path, fake_dist):
    spec, problems = problems_of(tmp_path, SPEC)
    assert problems == []
    assert spec.order == ("north", "avg")
    assert spec.sources["north"].options.sigma_m == pytest.approx(0.01)  # "1 cm"
    inst = spec.instruments["odo"]
    assert inst.serial.baudrate == 9600
    assert inst.mounting.rotation_rad[2] == pytest.approx(math.pi)
    assert spec.calibration["still"].window_s == (0, 2)
    assert spec.site.crs == "EPSG:25832"
    assert spec.input_path() == tmp_path / "session.h5"


@pytest.mark.parametrize(("edit", "expected"), [
    # unknown plugin -> the installed ones
    (("plugin = \"northward\"", "plugin = \"nortward\""),
     r":\d+: sources\.north\.plugin: no positioning plugin named 'nortward'; did you mean "
     r"'northward'\?; installed positioning: .*northward"),
    # unknown option -> closest names
    (("sigma_m = \"1 cm\"", "sigma = 0.01"),
     r"sources\.north\.options\.sigma: unknown option; did you mean 'sigma_m'"),
    # wrong type
    (("sigma_m = \"1 cm\"", "sigma_m = true"),
     r"sources\.north\.options\.sigma_m: must be a number in m, got True; give a value in m"),
    # wrong unit
    (("sigma_m = \"1 cm\"", "sigma_m = \"2 deg\""),
     r"sources\.north\.options\.sigma_m: '2 deg' is not convertible to m"),
    # a validator
    (("sigma_m = \"1 cm\"", "sigma_m = -1"),
     r"sources\.north\.options\.sigma_m: .*>= 0"),
    # an input stream no instrument provides
    (("inputs = [\"odo.distance\"]\ncalibration", "inputs = [\"odo.speed\"]\ncalibration"),
     r"sources\.north\.inputs: instrument 'odo' provides no stream 'speed'; its streams: "
     r"distance"),
    # an input of the wrong kind
    (("inputs = [\"north\"]", "inputs = [\"odo.distance\"]"),
     r"filters\.avg\.inputs: 'odo\.distance' \(a distance\) is not accepted here; this plugin "
     r"takes track"),
    # a missing required value (input)
    (("inputs = [\"north\"]", "inputs = []"),
     r"filters\.avg\.inputs: needs 1 input\(s\) of kind track for 'tracks', got 0; add one "
     r"of: north"),
    # unknown key in an entry
    (("calibration = [\"still\"]", "calibraton = [\"still\"]"),
     r"sources\.north\.calibraton: unknown key in a sources entry; did you mean 'calibration'"),
    # calibration that does not exist
    (("calibration = [\"still\"]", "calibration = [\"stil\"]"),
     r"sources\.north\.calibration: no calibration named 'stil'; did you mean 'still'"),
    # serial settings
    (("serial = { baudrate = 9600 }", "serial = { baudrate = \"fast\", parity = \"X\" }"),
     r"instruments\.odo\.serial\.baudrate: must be an integer"),
    (("mounting = { rotation_deg = [0, 0, 180] }", "mounting = { rotation_deg = [0, 180] }"),
     r"instruments\.odo\.mounting\.rotation_deg: must be a list of 3 values, got 2"),
    # the version key
    (("version = 1", "version = 7"),
     r":1: version: unsupported spec version 7; this ns1002 reads version 1"),
    (("version = 1", ""), r"version: missing; add `version = 1`"),
    (("[site]", "[sight]"), r"sight: unknown top-level key; did you mean 'site'"),
    (("window_s = [0, 2]", "window_s = [2, 0]"),
     r"calibration\.still\.window_s: must be \[start_s, end_s\] with start < end"),
])
def test_each_problem_names_key_and_fix(tmp_path, fake_dist, edit, expected):
    old, new = edit
    assert old in SPEC
    spec, problems = problems_of(tmp_path, SPEC.replace(old, new, 1))
    assert spec is None
    assert any(__import__("re").search(expected, p) for p in problems), problems


def test_missing_required_option(tmp_path, fake_dist):
    import attrs

    from ns1002_core.options import build_options, option

    @attrs.frozen
    class Opts:
        port_id: int = option(doc="Which port")

    obj, problems = build_options(Opts, {}, "instruments.x.options")
    assert obj is None
    assert problems[0].key == "instruments.x.options.port_id"
    assert "missing required option" in problems[0].message
    assert "port_id = ..." in problems[0].fix


def test_cycle_is_reported(tmp_path, fake_dist):
    text = SPEC.replace('inputs = ["north"]', 'inputs = ["north", "avg2"]') + (
        '\n[filters.avg2]\nplugin = "mean"\ninputs = ["avg"]\n')
    _, problems = problems_of(tmp_path, text)
    assert any("cycle: avg -> avg2 -> avg" in p or "cycle: avg2 -> avg -> avg2" in p
               for p in problems), problems
    assert any("remove one of these inputs" in p for p in problems)


def test_every_problem_at_once_with_lines(tmp_path, fake_dist):
    text = (SPEC.replace('plugin = "mean"', 'plugin = "meen"')
            .replace('sigma_m = "1 cm"', 'sigma_m = "x"').replace("version = 1", "version = 2"))
    path = tmp_path / "spec.toml"
    path.write_text(text)
    with pytest.raises(SpecError) as err:
        load_spec(path)
    lines = text.splitlines()
    by_key = {p.key: p for p in err.value.problems}
    assert {"version", "filters.avg.plugin", "sources.north.options.sigma_m"} <= set(by_key)
    for key, needle in [("version", "version = 2"), ("filters.avg.plugin", 'plugin = "meen"'),
                        ("sources.north.options.sigma_m", 'sigma_m = "x"')]:
        p = by_key[key]
        assert p.file == str(path)
        assert needle in lines[p.line - 1], (key, p.line)


def test_toml_syntax_error_has_a_line(tmp_path, fake_dist):
    _, problems = problems_of(tmp_path, "version = 1\n[site\ncrs = 1\n")
    assert problems and problems[0].startswith(f"{tmp_path / 'spec.toml'}:2: (syntax)")


def test_key_lines():
    text = 'version = 1\n[a.b]\nx = 1\nopts = { y = 2, z = "q" }\n[c]\n"d.e" = 3\n'
    lines = key_lines(text)
    assert lines["version"] == 1
    assert lines["a.b"] == 2 and lines["a.b.x"] == 3
    assert lines["a.b.opts.y"] == 4 and lines["a.b.opts.z"] == 4
    assert lines["c"] == 5


def test_live_session_needs_ports(tmp_path, fake_dist):
    text = SPEC.replace('input = "session.h5"', "live = true")
    _, problems = problems_of(tmp_path, text)
    assert any("instruments.odo: a live session needs a port" in p for p in problems)


def test_a_plugin_declares_its_own_top_level_table(tmp_path, fake_dist):
    """ns1002_spec_sections: a third party's table is checked with the rest (with its line),
    a misspelt one is suggested, and the built-in tables cannot be taken over."""
    import attrs

    from ns1002_core import hookimpl
    from ns1002_core.options import option
    from ns1002_core.registry import Registry

    @attrs.frozen
    class Survey:
        benchmark_m: float = option(0.0, unit="m", doc="height of the benchmark")

    class Hooks:
        @hookimpl
        def ns1002_spec_sections(self):
            return {"survey": Survey, "site": Survey}  # "site" is the kernel's: ignored

    reg = Registry()
    reg.pm.register(Hooks())
    path = tmp_path / "spec.toml"
    path.write_text(SPEC + '\n[survey]\nbenchmark_m = "12 cm"\n')
    assert check_spec(path, reg)[1] == []
    path.write_text(SPEC + '\n[survey]\nbenchmark_m = "12 s"\n')
    problems = check_spec(path, reg)[1]
    assert [p.key for p in problems] == ["survey.benchmark_m"]
    assert path.read_text().splitlines()[problems[0].line - 1] == 'benchmark_m = "12 s"'
    path.write_text(SPEC + '\n[survay]\nbenchmark_m = 1\n')
    problems = check_spec(path, reg)[1]
    assert [p.key for p in problems] == ["survay"] and "'survey'" in problems[0].fix
    # without the hook, [survey] is not a table the spec knows
    path.write_text(SPEC + '\n[survey]\nbenchmark_m = 1\n')
    assert [p.key for p in check_spec(path, Registry())[1]] == ["survey"]
