"""The fvr command: argument errors (one line, exit 2), `fvr render` without Qt, scripted screenshots."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from app.launcher import main, parse_args

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--tau", "abc"], "invalid float value"),
        (["--window", "500", "100"], "LO <= HI"),
        (["--window", "0", "1", "--tau", "3"], "cannot be combined"),
        (["--terms", "99"], "--terms"),
        (["--view", "sideways"], "invalid choice"),
        (["/no/such/file.nrrd"], "does not exist"),
        (["--screenshot", "/no/such/folder/out.png"], "does not exist"),
        (["--screenshot", "out.gif"], "must end in .png"),
        # issue 19: fvr render's effects options, with fvr render's checks
        (["--class", "300:100:red"], "swap them"),
        (["--class", "300::white", "--tau", "3"], "cannot be combined"),
        (["--class", "300::white", "--class-preset", "bone"], "not both"),
        (["--class-preset", "nope"], "unknown --class-preset"),
        (["--relief", "2"], "--relief needs --shade"),
        (["--depth-cue", "2"], "--depth-cue"),
    ],
)
def test_bad_arguments_one_line_exit_2(argv, match, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fvr: error:") and match in err


def test_good_arguments() -> None:
    args = parse_args(["--tau", "300", "--view", "left", "--terms", "4", "--basis", "fourier", "--quit"])
    assert args.tau == 300 and args.view == "left" and args.terms == 4 and args.quit and args.file is None


def _env(tmp_path: Path) -> dict:
    env = dict(os.environ)
    env["XDG_CONFIG_HOME"] = str(tmp_path / "config")  # never touch the user's settings
    env["PYTHONPATH"] = str(ROOT)
    return env


def _viewer(tmp_path: Path, *args: str, cwd: Path = ROOT, timeout: float = 300, **run) -> subprocess.CompletedProcess:
    """``python -m app.launcher ARGS`` in a fresh process with its own settings folder (stdout, stderr as text);
    ``run``: more arguments of ``subprocess.run``."""
    return subprocess.run(
        [sys.executable, "-m", "app.launcher", *args],
        capture_output=True,
        text=True,
        env=_env(tmp_path),
        timeout=timeout,
        cwd=cwd,
        **run,
    )


def test_fvr_render_dispatches_without_qt(tmp_path, phantom_nrrd) -> None:
    out = tmp_path / "render.png"
    code = (
        "import sys; from app.launcher import main; rc = main(['render', sys.argv[1], '-o', sys.argv[2], "
        "'--size', '64', '--terms', '4']); print('QT' if 'PySide6' in sys.modules else 'NOQT'); sys.exit(rc)"
    )
    res = subprocess.run(
        [sys.executable, "-c", code, str(phantom_nrrd), str(out)],
        capture_output=True,
        text=True,
        env=_env(tmp_path),
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip().endswith("NOQT")
    assert out.is_file() and (tmp_path / "render.png.json").is_file()


@pytest.mark.gui
def test_scripted_screenshot(tmp_path, phantom_nrrd) -> None:
    out = tmp_path / "shot.png"
    res = _viewer(
        tmp_path,
        str(phantom_nrrd),
        "--tau",
        "300",
        "--view",
        "left",
        "--size",
        "96",
        "--no-refine",
        "--screenshot",
        str(out),
        "--quit",
    )
    assert res.returncode == 0, res.stderr
    assert "Traceback" not in res.stderr
    from PIL import Image

    image = Image.open(out)
    assert image.size == (1360, 860)
    assert image.convert("L").getextrema()[1] > 100  # something bright was drawn


@pytest.mark.gui
def test_scripted_screenshot_of_a_file_with_warnings_and_given_spacing(tmp_path) -> None:
    """A .npy file opens with a spacing warning: batch mode printed it as an error and exited 1 without a
    screenshot. Now the warning is one line and the screenshot is taken; --spacing reaches the loader."""
    import numpy as np

    vol = tmp_path / "box.npy"
    data = np.zeros((24, 24, 24), np.float32)
    data[6:18, 6:18, 6:18] = 100.0
    np.save(vol, data)
    out = tmp_path / "shot.png"
    cmd = [
        str(vol),
        "--size",
        "64",
        "--no-refine",
        "--screenshot",
        str(out),
        "--quit",
    ]
    res = _viewer(tmp_path, *cmd)
    assert res.returncode == 0, res.stderr
    assert out.is_file()
    assert res.stderr.count("fvr: warning:") == 1 and "--spacing SI SJ SK" in res.stderr and "error" not in res.stderr
    res = _viewer(tmp_path, *cmd, "--spacing", "1", "1", "2.5")
    assert res.returncode == 0, res.stderr
    assert "warning" not in res.stderr


@pytest.mark.gui
def test_scripted_bad_file_exits_2_with_one_line(tmp_path) -> None:
    bad = tmp_path / "notes.nrrd"
    bad.write_text("not a volume\n")
    res = _viewer(tmp_path, str(bad), "--screenshot", str(tmp_path / "x.png"), "--quit")
    assert res.returncode == 2, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("fvr: error: ") and "notes.nrrd" in lines[0]
    assert not (tmp_path / "x.png").exists()


def test_spacing_needs_three_positive_numbers(capsys, tmp_path) -> None:
    vol = tmp_path / "some.npy"
    vol.write_bytes(b"")
    with pytest.raises(SystemExit) as exc:
        main([str(vol), "--spacing", "0", "1", "1"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--spacing" in err


def _limit_address_space(nbytes: int):
    import resource

    def apply() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (nbytes, nbytes))

    return apply


@pytest.mark.parametrize("argv", [["render", "vol.nrrd", "-o", "x.png"], ["vol.nrrd", "--quit"]])
def test_too_little_address_space_is_one_line_not_a_traceback(tmp_path, argv) -> None:
    """Issue 15 item 5: under `prlimit --as=300M` the imports failed with a 24-line traceback and exit 1."""
    (tmp_path / "vol.nrrd").write_bytes(b"")
    res = _viewer(tmp_path, *argv, cwd=tmp_path, timeout=120, preexec_fn=_limit_address_space(300 * 2**20))
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert "address-space limit of 300 MiB (ulimit -v)" in lines[0] and "raise the limit" in lines[0]


@pytest.mark.gui
def test_ctrl_c_in_batch_mode_says_interrupted(tmp_path, phantom_nrrd) -> None:
    """Issue 15 item 10: Ctrl-C in the viewer's batch mode printed an empty "fvr: error: " and exit status 2."""
    import signal
    import time

    shot = tmp_path / "shot.png"  # written when the run is done
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.launcher", str(phantom_nrrd), "--size", "96", "--screenshot", str(shot), "--quit"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(tmp_path),
        cwd=ROOT,
    )
    time.sleep(4.0)  # the window is up and the volume is being prepared
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    if proc.returncode == 0 or (proc.returncode == -signal.SIGINT and shot.is_file()):
        # done before the interrupt (its screenshot written); a SIGINT in the interpreter's last moments, after
        # Python has given the signal back to the system, ends it as the shell's Ctrl-C does (seen once in CI)
        pytest.skip("the run finished before the interrupt arrived")
    assert proc.returncode == 130, f"exit status {proc.returncode}, stdout {out!r}, stderr {err!r}"
    assert "fvr: interrupted" in err and "fvr: error: \n" not in err + "\n" and "Traceback" not in err


def test_effects_arguments_mean_what_fvr_render_means() -> None:
    from app.launcher import effects_of
    from fvr_core.classes import load_presets
    from fvr_core.cli import build_parser as render_parser
    from fvr_core.cli import check_effects_options

    argv = ["--class", "-100:150:skin", "--class", "300::white:0.5", "--depth-cue", "0.3", "--shade", "45"]
    args = parse_args(argv)
    assert check_effects_options(render_parser().parse_args(["v.nrrd", "-o", "v.png", *argv])) == list(
        args.colour_classes
    )
    eff = effects_of(args, 0.5)
    assert [c.transfer.describe() for c in eff.classes] == ["-100 <= value <= 150", "value >= 300"]
    assert eff.classes[1].weight == 0.5 and eff.depth == 0.3 and eff.light_deg == 45.0
    assert eff.relief_px == 2.0  # fvr render's default: 2 pixel sizes
    assert effects_of(parse_args([*argv, "--relief", "1.5"]), 0.5).relief_px == 3.0  # mm -> pixel sizes
    with pytest.raises(ValueError, match="--relief 100 mm is 200 pixel sizes"):
        effects_of(parse_args([*argv, "--relief", "100"]), 0.5)
    assert effects_of(parse_args(["--tau", "300"]), 0.5) is None
    assert effects_of(parse_args(["--class-preset", "bone"]), 0.5).classes == tuple(load_presets()["bone"])


def _red_pixels(path: Path) -> int:
    import numpy as np
    from PIL import Image

    rgb = np.asarray(Image.open(path).convert("RGB"), dtype=int)
    rgb = rgb[: int(0.6 * rgb.shape[0]), : int(0.6 * rgb.shape[1])]  # the image area, not the histogram's regions
    return int(np.count_nonzero((rgb[..., 0] > 90) & (rgb[..., 0] - rgb[..., 2] > 60)))


@pytest.mark.gui
def test_scripted_screenshot_with_colour_classes_depth_and_shading(tmp_path, phantom_nrrd) -> None:
    """Issue 19: --screenshot shows the classes, depth cue and shading of fvr render's options: the image is in
    colour (a red bone class), where the same run without them is grey."""
    common = [str(phantom_nrrd), "--size", "96", "--no-refine", "--quit"]
    runs = {}
    for name, extra in (
        ("grey", []),
        ("colour", ["--class", "300::red", "--class", "-100:150:#404040", "--depth-cue", "0.3", "--shade", "45"]),
    ):
        out = tmp_path / f"{name}.png"
        res = _viewer(tmp_path, *common, *extra, "--screenshot", str(out))
        assert res.returncode == 0, res.stderr
        assert "Traceback" not in res.stderr and out.is_file()
        runs[name] = (_red_pixels(out), res.stdout)
    assert "2 colour classes · depth cue 0.30 · shading 2 px at 45°" in runs["colour"][1]
    assert "colour classes" not in runs["grey"][1]
    assert runs["colour"][0] > runs["grey"][0] + 20000, runs  # the canvas shows red bone


@pytest.mark.gui
def test_scripted_relief_the_viewer_cannot_show_is_one_line_exit_2(tmp_path, phantom_nrrd) -> None:
    out = tmp_path / "shot.png"
    cmd = [str(phantom_nrrd), "--size", "96", "--no-refine", "--quit"]
    res = _viewer(tmp_path, *cmd, "--shade", "45", "--relief", "1000", "--screenshot", str(out))
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("fvr: error: --relief 1000 mm is")
    assert not out.exists()
