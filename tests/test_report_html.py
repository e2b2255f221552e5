"""The HTML report: content, escaping, determinism, and (marked ``browser``) a real headless chromium."""

from __future__ import annotations

import base64
import html
import json
import os
import re
import struct
import sys
from pathlib import Path

import numpy as np
import pytest

from robacc.report.html import render_report_html, write_report_html

sys.path.insert(0, str(Path(__file__).parent))
import browser

HOSTILE = "<script>alert('x')</script>&$x$"


def _doc() -> dict:
    """A report document shaped like ``robacc assess``'s, with one hostile name and one single-cycle point."""
    pts = []
    for i, name in enumerate(["P1", "P2", HOSTILE, "P4"]):
        single = i == 3
        pts.append(
            {
                "point": name,
                "positioning_error_mm": 4.0 + 0.1 * i,
                "n_cycles": 1 if single else 30,
                "AP_mm": 4.0 + 0.1 * i,
                "AP_x_mm": 2.0 + 0.01 * i,
                "AP_y_mm": 0.1 * i,
                "AP_z_mm": -3.5,
                "RP_mm": None if single else 0.03 + 0.001 * i,
                "RP_reason": "a single cycle" if single else None,
            }
        )
    return {
        "robot": "KUKA <KR 6> & co",
        "method": "joint",
        "success": True,
        "message": "converged in 5 iterations",
        "registration": {
            "kind": "rigid SE(3), estimated together with the joint offsets",
            "T_tracker_base": np.eye(4).tolist(),
            "T_base_tracker": np.eye(4).tolist(),
            "rms_residual_mm": 0.34,
        },
        "identified": {"dtheta2_deg": 0.5, "dtheta2_std_deg": 0.06},
        "identifiability": {
            "condition_number": 31.6,
            "unidentifiable": ["dtheta1"],
            "reasons": {"dtheta1": "same effect as a rotation of the base about z0 <z>"},
            "weakly_identifiable": [],
        },
        "points": pts,
        "notes": ["AP depends on the registration; RP does not."],
    }


def _positions(doc: dict) -> tuple[dict, dict, dict]:
    rng = np.random.default_rng(7)
    names = [p["point"] for p in doc["points"]]
    pc = {n: np.array([400.0, 0.0, 500.0]) + rng.uniform(-200, 200, 3) for n in names}
    pa = {n: pc[n] + rng.normal(0, 3, 3) for n in names}
    res = {n: rng.normal(0, 0.3, 3) for n in names}
    return pc, pa, res


@pytest.fixture(scope="module")
def page() -> str:
    doc = _doc()
    pc, pa, res = _positions(doc)
    return render_report_html(doc, p_commanded_mm=pc, p_attained_mm=pa, residuals_mm=res)


def _point_rows(page: str) -> list[str]:
    body = page.split('<table class="points">', 1)[1].split("</tbody>", 1)[0]
    return re.findall(r"<tr><td>(.*?)</td>", body.split("<tbody>", 1)[1])


def test_one_table_row_per_point_in_order(page):
    assert _point_rows(page) == [html.escape(p["point"]) for p in _doc()["points"]]


def test_hostile_text_is_escaped(page):
    assert "<script" not in page
    assert html.escape(HOSTILE) in page
    assert "KUKA &lt;KR 6&gt; &amp; co" in page
    assert "about z0 &lt;z&gt;" in page


def test_undefined_rp_is_shown_compactly(page):
    assert '<td class="undef">n/a (1 cycle)</td>' in page
    assert "RP bars omitted where RP is undefined: P4." in page


def test_identifiability_and_notes(page):
    assert "<code>dtheta1</code>: same effect as a rotation" in page
    assert "<li>AP depends on the registration; RP does not.</li>" in page
    assert "dtheta2_deg" in page
    # the standard error sits beside its value, not in a row of its own
    assert "<td><code>dtheta2_deg</code></td><td class=num>0.5</td><td class=num>0.06</td>" in page
    assert "dtheta2_std_deg" not in page


def test_self_contained_with_three_sized_figures(page):
    assert not re.search(r"(src|href)=\"(?!data:)", page)
    assert "http://" not in page and "https://" not in page
    imgs = re.findall(
        r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)" width="(\d+)" height="(\d+)" alt="([^"]+)"',
        page,
    )
    assert len(imgs) == 3
    for b64, w, h, _alt in imgs:
        png = base64.b64decode(b64)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        assert struct.unpack(">II", png[16:24]) == (int(w), int(h))
        assert b"Software" not in png


def test_arrow_scale_is_stated(page):
    m = re.search(r"lengths scaled ×(\d+(?:\.\d+)?)", page)
    assert m and float(m.group(1)) >= 1


def test_deterministic():
    doc = _doc()
    pc, pa, res = _positions(doc)
    a = render_report_html(doc, p_commanded_mm=pc, p_attained_mm=pa, residuals_mm=res)
    b = render_report_html(
        json.loads(json.dumps(doc)), p_commanded_mm=pc, p_attained_mm=pa, residuals_mm=res
    )
    assert a == b


def test_without_positions_or_residuals_says_so():
    page = render_report_html(_doc())
    assert "Commanded positions were not given" in page
    assert "Per-point registration residuals were not given" in page
    assert page.count("<img ") == 3


def test_wrong_vector_shape_is_rejected_before_work():
    with pytest.raises(ValueError, match=r"Expected p_commanded_mm\['P1'\] of shape \(3,\), got"):
        render_report_html(_doc(), p_commanded_mm={"P1": [1.0, 2.0]})


def test_write_report_html(tmp_path):
    out = tmp_path / "sub" / "report.html"
    write_report_html(_doc(), out)
    assert out.read_text(encoding="utf-8") == render_report_html(_doc())


# --- real browser ------------------------------------------------------------------------------

# Inserted only into a test copy of the page: records errors from the start, then measures the images.
_PROBE_HEAD = """<script>
window.__errors = [];
window.addEventListener("error", function (e) { window.__errors.push(String(e.message || e)); }, true);
var __ce = console.error;
console.error = function () {
  window.__errors.push(Array.prototype.join.call(arguments, " "));
  __ce.apply(console, arguments);
};
</script>"""
_PROBE_TAIL = """<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.map.call(document.images, function (im) {
    var b = im.getBoundingClientRect();
    return {nw: im.naturalWidth, nh: im.naturalHeight, w: b.width, h: b.height, complete: im.complete};
  });
  var pre = document.createElement("pre");
  pre.id = "result";
  var rows = document.querySelectorAll("table.points tbody tr").length;
  pre.textContent = JSON.stringify({imgs: imgs, errors: window.__errors, rows: rows});
  document.body.appendChild(pre);
});
</script>"""


def _probe(page_html: str) -> str:
    head = page_html.replace("<head>", "<head>" + _PROBE_HEAD, 1)
    return head.replace("</body>", _PROBE_TAIL + "</body>", 1)


def _result(dom: str) -> dict:
    m = re.search(r'<pre id="result">(.*?)</pre>', dom, re.S)
    assert m, f"probe result missing from the dumped DOM ({len(dom)} chars)"
    return json.loads(html.unescape(m.group(1)))


@pytest.fixture(scope="module")
def chromium() -> str:
    exe = browser.find_chromium()
    if exe is None:
        pytest.skip("no chromium: install Debian's chromium to run the browser check")
    return exe


@pytest.mark.browser
def test_probe_detects_errors(chromium, tmp_path):
    """The checks below are not vacuous: a broken page is caught both ways."""
    bad = tmp_path / "bad.html"
    bad.write_text(
        _probe(
            '<html><head></head><body><img src="data:image/png;base64,AAAA" width="10" height="10">'
            "<script>nosuch();</script></body></html>"
        ),
        encoding="utf-8",
    )
    run = browser.dump_dom(chromium, bad)
    r = _result(run.stdout)
    assert run.console_errors()
    assert any("nosuch" in e for e in r["errors"])
    assert r["imgs"][0]["nw"] == 0


@pytest.mark.browser
def test_report_in_chromium(chromium, page, tmp_path):
    report = tmp_path / "report.html"
    report.write_text(page, encoding="utf-8")
    probe = tmp_path / "probe.html"
    probe.write_text(_probe(page), encoding="utf-8")

    run = browser.dump_dom(chromium, probe)
    assert run.returncode == 0, run.stderr[-2000:]
    assert run.console_errors() == []
    r = _result(run.stdout)
    assert r["errors"] == []
    assert r["rows"] == len(_doc()["points"])
    assert len(r["imgs"]) == 3
    for im in r["imgs"]:
        assert im["complete"] and im["nw"] > 100 and im["nh"] > 100
        assert im["w"] > 0.5 * im["nw"] and im["h"] > 0.5 * im["nh"]
        # Displayed at the PNG's aspect ratio (width/height attributes plus height: auto).
        assert abs(im["w"] / im["h"] - im["nw"] / im["nh"]) < 0.02 * im["nw"] / im["nh"]

    out_dir = Path(os.environ.get("ROBACC_SCREENSHOT_DIR", tmp_path))
    out_dir.mkdir(parents=True, exist_ok=True)
    shot = out_dir / "report_screenshot.png"
    run = browser.screenshot(chromium, report, shot)
    assert run.returncode == 0, run.stderr[-2000:]
    png = shot.read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert struct.unpack(">II", png[16:24]) == (1200, 2000)


def test_base_reference_is_shown():
    doc = _doc()
    assert "base reference" not in render_report_html(doc)
    doc["base_reference"] = {"kind": "12 mounting-plane points <BP>", "rms_residual_mm": 0.0014}
    page = render_report_html(doc)
    assert "<th>base reference</th><td>12 mounting-plane points &lt;BP&gt;, RMS residual" in page
    assert "0.0014 mm" in page


def _cube_doc(n_cubes: int = 8) -> dict:
    """A cube series' document: 9 poses per cube, one cycle, orientations, body diagonals."""
    rng = np.random.default_rng(3)
    pts, cubes, dist = [], [], []
    labels = ["centre", *(f"c{k}" for k in range(1, 9))]
    for c in range(n_cubes):
        name = f"cube{c + 1:02d}_100mm"
        names = [f"{name}_{lab}" for lab in labels]
        for n in names:
            e = rng.normal(0, 0.5, 3)
            pts.append(
                {
                    "point": n, "positioning_error_mm": float(np.linalg.norm(e)), "n_cycles": 1,
                    "AP_mm": float(np.linalg.norm(e)), "AP_x_mm": e[0], "AP_y_mm": e[1],
                    "AP_z_mm": e[2], "RP_mm": None, "RP_reason": "RP needs at least 2 cycles, got 1",
                    "AP_a_deg": 0.01, "AP_b_deg": -0.02, "AP_c_deg": 0.03, "RP_a_deg": None,
                    "RP_b_deg": None, "RP_c_deg": None, "U_AP_mm": 0.05, "U_RP_mm": None,
                    "commanded_mm": (rng.uniform(-50, 50, 3) + np.array([500, 100 * c, 600])).tolist(),
                    "attained_mm": [0.0, 0.0, 0.0], "registration_residual_mm": e.tolist(),
                }
            )  # fmt: skip
        cubes.append(
            {"cube": name, "edge_mm": 100.0, "centre_mm": [500.0, 100.0 * c, 600.0],
             "n_cycles": 1, "points": names}
        )  # fmt: skip
        dist.append(
            {"cube": name, "pair": "c1-c4", "n_cycles": 1, "D_commanded_mm": 173.2,
             "AD_mm": -0.25, "AD_x_mm": -0.1, "AD_y_mm": 0.1, "AD_z_mm": 0.0, "RD_mm": None}
        )  # fmt: skip
    doc = _doc()
    doc.update(points=pts, cubes=cubes, distances=dist, method="registration")
    doc["summary"] = {"AP_max_mm": 1.0, "worst_point": pts[0]["point"], "n_poses": len(pts)}
    return doc


def test_cube_series_is_grouped_with_orientation_and_distances():
    page = render_report_html(_cube_doc())
    assert page.count('<table class="cube">') == 8 and page.count("<details>") >= 9
    assert '<table class="cubes">' in page and "<h2>Summary (ISO 9283)</h2>" in page
    assert "<th>AP_a [deg]</th>" in page and "<th>RP_c [deg]</th>" in page
    assert "AD = mean attained distance − commanded distance" in page
    assert '<td class="undef">n/a (1 cycle)</td>' in page
    assert "undefined (RP needs" not in page
    # 72 poses: AP as a histogram/CDF, vectors one cube at a time, no residual chart
    alts = re.findall(r'alt="([^"]+)"', page)
    assert alts == [
        "3-D error vectors, one panel per cube",
        "Histogram and cumulative distribution of AP",
    ]
    assert "No registration-residual chart" in page
    assert "<h2>Identified parameters</h2>" in page  # _doc() has dtheta2


def test_no_empty_identified_section():
    doc = _doc()
    doc["identified"] = {}
    assert "<h2>Identified parameters</h2>" not in render_report_html(doc)


def test_started_in_a_child_process_gives_the_same_page():
    from robacc.report.html import start_report_html

    doc = _doc()
    pending = start_report_html(doc)
    assert pending() == render_report_html(doc)


def test_a_failure_of_the_child_renderer_is_raised_by_the_call():
    from robacc.report.html import start_report_html

    pending = start_report_html({"points": "not a list"})
    with pytest.raises(ValueError, match="'points' list"):
        pending()


def test_large_set_cdf_is_decimated_and_says_so():
    from robacc.report.html import _MAX_CDF_POINTS, _fig_distribution

    rng = np.random.default_rng(2)
    n = 3 * _MAX_CDF_POINTS + 7
    points = [{"AP_mm": float(a), "RP_mm": None} for a in rng.gamma(4.0, 0.05, n)]
    fig, caption = _fig_distribution(points)
    line = fig.axes[1].get_lines()[0]
    assert len(line.get_xdata()) <= _MAX_CDF_POINTS + 1
    assert line.get_xdata()[-1] == max(p["AP_mm"] for p in points)  # the staircase ends at 1
    assert line.get_ydata()[-1] == 1.0
    assert f"every 4th of the {n} sorted values" in caption
