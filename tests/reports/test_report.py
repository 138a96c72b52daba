"""The PDF read back: text (pypdf), images, page rendering (pypdfium2), and the run-folder files."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import open3d as o3d
import pypdf
import pypdfium2
import pytest

from inspection.cli import main as ocfn_main
from reports import ReportError, build_report
from reports.pdf import fmt
from tests.helpers.runfolder import copy_run


def _pages_text(pdf: Path) -> list[str]:
    return [page.extract_text() for page in pypdf.PdfReader(pdf).pages]


def _flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def _image_count(pdf: Path) -> int:
    return sum(len(page.images) for page in pypdf.PdfReader(pdf).pages)


def _rendered_pages(pdf: Path) -> list[np.ndarray]:
    document = pypdfium2.PdfDocument(str(pdf))
    try:
        return [np.asarray(page.render(scale=0.5).to_pil().convert("L")) for page in document]
    finally:
        document.close()


def test_sweep_report_holds_the_verdict_and_the_analysis_numbers(sweep_run):
    pdf = sweep_run / "report.pdf"
    analysis = json.loads((sweep_run / "analysis.json").read_text())
    pages = _pages_text(pdf)
    text = _flat(" ".join(pages))
    first = _flat(pages[0])
    assert "OCFN Inspect acceptance report" in first and "PASS" in first
    for criterion in analysis["criteria"]:
        assert criterion["name"] in first
        assert fmt(criterion["measured"]) in first
        assert criterion["status"] in first
    assert f"{fmt(analysis['criteria'][0]['measured'])} ± " \
           f"{fmt(analysis['criteria'][0]['uncertainty'])}" in first
    assert "KDC101, serial 27000001, firmware 3.0.10" in first
    assert "operator A. Tester" in first  # from the recipe: the manifest has none
    fit = analysis["step_response"]["fit"]
    assert f"slope {fmt(fit['slope'])} ± {fmt(fit['slope_u'])}" in text
    for step in analysis["step_response"]["steps"]:
        assert fmt(step["measured_um"]) in text
    for plane in analysis["planes"]:
        assert f"Step 0, region {plane['region']}: flatness (peak to valley) " \
               f"{fmt(plane['ptv_um'], 4)} µm" in text
    # the refit is every pixel's, outliers included, with the span that leaves the rarest out
    assert "outliers included" in text and "0.1–99.9 % span" in text
    assert "commanded displacement (µm)" in text and "residual (µm)" in text
    assert "Depth comparison" in text and "Appendix A: recipe" in text
    assert analysis["uncertainty_statement"][:40] in text
    for number, page in enumerate(pages, start=1):  # header and footer on every page
        assert f"run {analysis['run_id']}" in page
        assert f"page {number} of {len(pages)}" in page


def test_sweep_report_images_pages_and_files(sweep_run):
    pdf = sweep_run / "report.pdf"
    # 4 deviation maps x (3D + 2D) + view, stereo, OCFN and 3D surface
    assert _image_count(pdf) == 4 * 2 + 4
    _assert_every_view_rendered(sweep_run, pdf, 4 + 1)
    figures = sorted(p.name for p in (sweep_run / "figures").iterdir())
    assert "step_response.png" in figures and "step_residuals.png" in figures
    assert "deviation_step0000_r0c0_3d.png" in figures and "surface_step0000_3d.png" in figures
    clouds = sweep_run / "clouds"
    assert len(list(clouds.glob("step????.ply"))) == 6
    cloud = o3d.io.read_point_cloud(str(clouds / "step0003.ply"))
    depth = np.asarray(cloud.points)[:, 2]
    assert len(depth) > 0.9 * 160 * 120 and np.median(depth) == pytest.approx(212.59, abs=0.01)
    deviation = o3d.io.read_point_cloud(str(clouds / "step0000_r0c0_deviation.ply"))
    # the region's measured pixels (the fixture's stereo answers 65 % of them), not its fill
    assert len(deviation.points) > 1500 and deviation.has_colors()
    assert not [p for p in sweep_run.rglob(".*") if p.is_file()]  # no temporary files


def test_card_report_marks_the_failed_card(card_run):
    pdf = card_run / "report.pdf"
    analysis = json.loads((card_run / "analysis.json").read_text())
    text = _flat(" ".join(_pages_text(pdf)))
    assert "FAIL" in _pages_text(pdf)[0] and "operator Q. Engineer" in text
    rows = {c["label"]: c for c in analysis["cards"]}
    assert rows["9"]["status"] == "FAIL" and rows["8"]["status"] == "PASS"
    for card in analysis["cards"]:
        assert f"{card['label']} {fmt(card['nominal_mm'])} {fmt(card['measured_mm'])}" in text
        assert fmt(card["error_pct"], 4) in text
    assert "nominal depth (mm)" in text and "depth error (%)" in text
    assert (card_run / "figures" / "cards.png").is_file()
    assert (card_run / "figures" / "card_errors.png").is_file()
    # six deviation maps x (3D + 2D), the cards image, view, stereo, OCFN and 3D surface
    assert _image_count(pdf) == 6 * 2 + 1 + 4
    _assert_every_view_rendered(card_run, pdf, 6 + 1)


def _assert_every_view_rendered(run: Path, pdf: Path, views: int) -> None:
    import cv2

    assert f"Open3D ray caster (CPU), {views} views" in _flat(_pages_text(pdf)[0])
    assert "unavailable" not in _flat(" ".join(_pages_text(pdf)))
    rendered = sorted((run / "figures").glob("*_3d.png"))
    assert len(rendered) == views
    for png in rendered:
        image = cv2.imread(str(png))
        assert image.shape == (540, 720, 3)
        drawn = (image.min(axis=2) < 250).mean()
        assert 0.02 < drawn < 0.95, png.name  # the surface is in view, on the background
    for page in _rendered_pages(pdf):
        assert page.shape[0] > 300 and page.std() > 5  # not blank


def test_fallback_without_3d_says_so(fresh_sweep, no_3d):
    pdf = build_report(fresh_sweep)
    text = _flat(" ".join(_pages_text(pdf)))
    assert "3D views unavailable (3D rendering disabled by OCFN_REPORT_3D=0)" in text
    assert "2D maps are shown alone where a view is missing" in text
    assert not list((fresh_sweep / "figures").glob("*_3d.png"))
    assert len(list((fresh_sweep / "figures").glob("deviation_*_2d.png"))) == 4
    assert _image_count(pdf) == 4 + 3  # the 2D maps, view, stereo, OCFN


def test_rebuilt_from_a_copy_matches_the_original(fresh_sweep, tmp_path, no_3d):
    original = build_report(fresh_sweep)
    copy = copy_run(fresh_sweep, tmp_path / "elsewhere")
    rebuilt = build_report(copy, out=tmp_path / "again.pdf")
    assert rebuilt == tmp_path / "again.pdf" and not (copy / "report.pdf").exists()

    def content(pdf):
        return [re.sub(r"Report built \S+", "", t) for t in _pages_text(pdf)]

    assert content(original) == content(rebuilt)
    for figure in (fresh_sweep / "figures").iterdir():
        if figure.suffix == ".png" and "deviation" in figure.name:
            assert (copy / "figures" / figure.name).read_bytes() == figure.read_bytes()


def test_cli_builds_and_reports_errors(fresh_sweep, tmp_path, no_3d, capsys):
    out = tmp_path / "cli.pdf"
    assert ocfn_main(["report", str(fresh_sweep), "--operator", "B. Inspector",
                      "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert "operator B. Inspector" in _flat(_pages_text(out)[0])
    (fresh_sweep / "manifest.json").write_text('{"format": "ocfn-run/2"}')
    assert ocfn_main(["report", str(fresh_sweep)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ocfn report: error: ") and "'format' must be 'ocfn-run/1'" in err


def test_out_may_not_be_a_folder(fresh_sweep, tmp_path):
    with pytest.raises(ReportError, match="must be a file path, not a folder"):
        build_report(fresh_sweep, out=tmp_path)


def test_cards_the_analysis_did_not_find(tmp_path, no_3d):
    from tests.helpers import runfolder

    run = runfolder.make_card_run(tmp_path, size=(96, 64))
    analysis = json.loads((run / "analysis.json").read_text())
    lost = analysis["cards"][2]
    lost.update(measured_mm=None, error_mm=None, error_pct=None, u_mm=None, bbox_px=None,
                mask=None, status="FAIL", note="no plane matched this card")
    analysis["criteria"][2].update(measured=None, uncertainty=None, margin=None,
                                   status="FAIL", note="not measured")
    analysis["planes"] = [p for p in analysis["planes"] if p["region"] != "card-10"]
    analysis["verdict"] = "FAIL"
    (run / "analysis.json").write_text(json.dumps(analysis))
    text = _flat(" ".join(_pages_text(build_report(run))))
    assert "Card 10: no plane matched this card." in text and "not measured" in text


def test_an_interrupted_run_is_reported_as_incomplete(fresh_sweep, no_3d):
    manifest = json.loads((fresh_sweep / "manifest.json").read_text())
    manifest.update(status="interrupted", error="stage limit switch", ended_utc=None)
    (fresh_sweep / "manifest.json").write_text(json.dumps(manifest))
    analysis = json.loads((fresh_sweep / "analysis.json").read_text())
    analysis["verdict"] = "INCOMPLETE"
    (fresh_sweep / "analysis.json").write_text(json.dumps(analysis))
    first = _flat(_pages_text(build_report(fresh_sweep))[0])
    assert "INCOMPLETE" in first
    assert "interrupted (stage limit switch)" in first
    assert "Note: run status is 'interrupted', not 'completed'" in first


def test_each_map_gets_its_band_when_tolerances_differ(tmp_path, no_3d):
    from tests.helpers import runfolder

    run = runfolder.make_sweep_run(tmp_path, n_steps=2, size=(96, 72))
    analysis = json.loads((run / "analysis.json").read_text())
    for plane, tolerance in zip(analysis["planes"], (10.0, 20.0, 20.0, None), strict=True):
        plane["tolerance_um"] = tolerance
    (run / "analysis.json").write_text(json.dumps(analysis))
    text = _flat(" ".join(_pages_text(build_report(run))))
    assert text.count("tolerance ±10 µm") == 2  # on the colour bar and in the caption
    assert text.count("tolerance ±20 µm") == 4
    assert "no tolerance set (no green band)" in text


def test_a_margin_is_printed_to_three_significant_digits(fresh_sweep, no_3d):
    analysis = json.loads((fresh_sweep / "analysis.json").read_text())
    analysis["criteria"][0]["margin"] = -0.0342153
    (fresh_sweep / "analysis.json").write_text(json.dumps(analysis))
    first = _flat(_pages_text(build_report(fresh_sweep))[0])
    assert "-0.0342" in first and "-0.034215" not in first
