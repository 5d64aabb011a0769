"""Issue 16 in pack sim's figure and summary: the tracking panel plots the errors the summary's
RMS figures are made of, and the text names each waypoint's time."""

import math

import matplotlib.image as mpimg

from sim_harness import record, runner, scenario
from sim_harness.figures import plots


def test_the_tracking_panel_plots_the_summarys_errors(tmp_path):
    run = runner.run(scenario.load("tip"), controller="trim")
    s = run.metrics.summary()
    t, a, y, h = plots.tracking_series(run)
    start = run.scenario.waypoints()[0][0]
    inside = [k for k, tk in enumerate(t) if tk >= start]  # the RMS counts from the first waypoint
    rms = math.sqrt(sum(a[k] ** 2 for k in inside) / len(inside))
    assert math.isclose(rms, s["trajectory_rms_orientation_error_deg"], rel_tol=1e-9)
    rms_h = math.sqrt(sum(h[k] ** 2 for k in inside) / len(inside))
    assert math.isclose(rms_h, 1000.0 * s["trajectory_rms_height_error_m"], rel_tol=1e-9)
    assert max(abs(a[k]) for k in inside) == s["trajectory_max_orientation_error_deg"]
    png = plots.run_figure(run, tmp_path / "tip.png")
    img = mpimg.imread(png)
    assert img.shape[1] > 1.3 * 12 * 110  # three panels: wider than the two-panel figure
    text = record.summary_text(run)
    assert "time to each (from the one before's time)" in text
    assert "%.2f s" % s["trajectory_waypoint_time_s"][1] in text
