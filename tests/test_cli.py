"""The hiergrasp command on real renders."""

import pytest

from drake_hiergrasp.cli import main


def test_render_writes_images_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "render"
    assert main(["render", "--out", str(out), "--no-meshcat"]) == 0
    for name in ("head_color.png", "head_depth.png", "head_depth.npy", "overview.png"):
        assert (out / name).stat().st_size > 1000
    assert str(out.resolve()) in capsys.readouterr().out
    before = (out / "head_color.png").stat().st_mtime_ns
    assert main(["render", "--out", str(out), "--no-meshcat"]) == 2
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err and "Traceback" not in err
    assert (out / "head_color.png").stat().st_mtime_ns == before


def test_bad_scenario_is_one_clear_line(tmp_path, capsys):
    assert main(["render", "--scenario", "no_such_scene", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no_such_scene" in err[0]


@pytest.mark.slow
def test_demo_writes_head_view_overview_and_meshcat_html(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    html = (out / "scene.html").read_text()
    assert "<html" in html.lower() and len(html) > 10000
    assert (out / "overview.png").exists() and (out / "head_color.png").exists()
