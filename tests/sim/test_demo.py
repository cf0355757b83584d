"""`ns1002 demo`, the README's main job: no hardware, one command, three pipelines."""

from __future__ import annotations

from ns1002_core.cli import main
from tests.docfigures import assert_states, stated


def test_demo_writes_plots_and_a_summary_and_the_improved_chain_is_better(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "original:" in printed and "improved:" in printed and "kalman/smoothed" in printed
    assert "seed_sensors:" in printed and "ins/smoothed" in printed
    assert (out / "demo.md").read_text().startswith("# ns1002 demo: KloakStik22, seed 1")
    for name in ("original", "improved"):
        assert (out / name / "plots" / "route.png").stat().st_size > 10_000
        assert (out / name / "summary" / "summary.md").exists()
        assert (out / f"{name}.toml").exists()
    # the improved pipeline also reports the run and exports its pipes and observations
    improved = out / "improved"
    page = (improved / "report" / "report.html").read_text()
    assert page.count('class="observation"') == 5 and 'id="fig-plan"' in page
    for export in ("gis/inspection.gpkg", "gis/inspection.geojson", "kml/inspection.kml",
                   "dxf/inspection.dxf"):
        assert (improved / export).stat().st_size > 1000, export
    from ns1002_core.sim.evaluate import evaluate_session

    orig = {m.name: m for m in evaluate_session(out / "original" / "KloakStik22.results.h5")}
    best = {m.name: m for m in evaluate_session(out / "improved" / "KloakStik22.results.h5")}
    kal = next(m for n, m in orig.items() if n.startswith("kalman") and "filtered" in n)
    smooth = next(m for n, m in best.items() if n.startswith("kalman") and "smoothed" in n)
    # the 2009 chain leaves the +-0.5 m band; the improved one stays far closer
    assert kal.max_error_m > 0.5
    assert smooth.rms_error_m < 0.5 * kal.rms_error_m
    # the README states the improved chain's figures on this run (`ns1002 demo`): asserted
    # here, read from the README, so its numbers cannot drift from what the demo gives
    best_f = next(m for n, m in best.items() if n.startswith("kalman") and "filtered" in n)
    s_max, f_max = stated("README.md", r"keeps KloakStik22 within (\d+\.\d+) m everywhere "
                                       r"\(smoothed; filtered (\d+\.\d+) m\), seed 1")
    assert_states("README.md", s_max, smooth.max_error_m, "the smoothed max error")
    assert_states("README.md", f_max, best_f.max_error_m, "the filtered max error")
    assert smooth.max_error_m < 0.5  # the +-0.5 m target, met on this run
    nees_f, nees_s = stated("README.md", r"mean NEES (\d+) filtered and (\d+) smoothed")
    assert_states("README.md", nees_f, best_f.mean_nees, "the filtered mean NEES")
    assert_states("README.md", nees_s, smooth.mean_nees, "the smoothed mean NEES")
    # and the INS on the original's instruments: stated in the README, asserted from it
    ins = {m.name: m for m in evaluate_session(out / "seed_sensors" / "KloakStik22.results.h5")}
    ins_s = next(m for n, m in ins.items() if n.startswith("ins") and "smoothed" in n)
    i_max, = stated("README.md", r"it keeps KloakStik22 within (\d+\.\d+) m \(smoothed\)")
    assert_states("README.md", i_max, ins_s.max_error_m, "the INS's smoothed max error")
    i_nees, = stated("README.md", r"3-sigma ellipse on 100 % of epochs, mean NEES (\d+\.\d+)")
    assert_states("README.md", i_nees, ins_s.mean_nees, "the INS's smoothed mean NEES")
    assert ins_s.max_error_m < smooth.max_error_m and ins_s.inside_3sigma_fraction >= 0.99
