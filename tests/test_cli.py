"""The command line as a user meets it: one-line errors, nothing left behind, quiet Blender, progress."""

from __future__ import annotations

import json

import pytest
import yaml

from tests.conftest import DEMO_MESH, REPO, cli_in_process, grid_terrain, noise_texture, run_cli, write_textured_obj

SMALL = ["--width", "32", "--height", "24", "--device", "cpu"]


def assert_clean_error(result, needle: str, out=None):
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("synthgen") and "error" in lines[0]
    assert needle in lines[0], lines[0]
    assert "Traceback" not in result.stderr + result.stdout
    if out is not None:
        assert not (out / "manifest.json").exists()


@pytest.fixture
def faceless_obj(tmp_path):
    p = tmp_path / "points.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    return p


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--n", "0"], "--n must be a positive"),
        (["--n", "-3"], "--n must be a positive"),
        (["--n", "2", "--altitude", "50", "10"], "0 < MIN <= MAX"),
        (["--n", "2", "--altitude", "-5", "10"], "0 < MIN <= MAX"),
        (["--n", "2", "--tilt", "90"], "--tilt must be in [0, 90)"),
        (["--n", "2", "--tilt", "120"], "--tilt must be in [0, 90)"),
        (["--n", "2", "--bogus-flag"], "unrecognized arguments: --bogus-flag"),
        (["--n", "two"], "invalid int value"),
    ],
)
def test_bad_settings(tmp_path, args, needle):
    out = tmp_path / "out"
    result = cli_in_process("render", "--mesh", str(DEMO_MESH), "--out", str(out), *SMALL, *args)
    assert_clean_error(result, needle, out)
    assert not out.exists()


def test_bad_mesh_files(tmp_path, faceless_obj):
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"\x00\xff" * 300)
    nan_obj = tmp_path / "nan.obj"
    nan_obj.write_text("v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    cases = [
        (tmp_path / "missing.obj", "does not exist"),
        (empty, "is empty"),
        (garbage, "is not a PLY file"),
        (faceless_obj, "has no faces"),
        (nan_obj, "non-finite"),
        (tmp_path / "mesh.xyz", "does not exist"),
    ]
    (tmp_path / "notamesh.txt").write_text("hello")
    cases.append((tmp_path / "notamesh.txt", "unsupported format"))
    for mesh, needle in cases:
        out = tmp_path / f"out_{mesh.stem}"
        result = cli_in_process("render", "--mesh", str(mesh), "--n", "2", "--out", str(out), *SMALL)
        assert_clean_error(result, needle, out)
        assert not out.exists()


SEQUENCE = ["--trajectory", "random", "--sequences", "1", "--frames", "2", "--n", "2"]
# Every setting that names a file, each with the rest of a job it belongs to, and its needle.
FILE_SETTINGS = {
    "--config": (["--n", "1"], "config file"),
    "--camera": (["--n", "1"], "camera file"),
    "--radar": (["--n", "1"], "radar model file"),
    "--lidar": (["--n", "1"], "lidar model file"),
    "--camera-effects": (["--n", "1"], "camera effects file"),
    "--imu-noise": ([*SEQUENCE, "--imu", "100"], "IMU noise file"),
    "--trajectory": (["--sequences", "1", "--frames", "2", "--n", "2"], "pose file"),
    "--poses": ([], "pose source"),
}
BAD_FILES = {
    "not YAML": "key: [1, 2\n",
    "a string": "hello\n",
    "a list": "- 1\n- 2\n",
    "a mapping of nothing it knows": "colour: blue\n",
    "missing": None,
}


@pytest.mark.parametrize("setting", FILE_SETTINGS)
def test_every_bad_settings_file_is_one_line_and_writes_nothing(tmp_path, setting):
    """Each file a setting names, unreadable or of the wrong shape, is refused in one line before the output
    folder is made (a bad --imu-noise once left OUT/.synthgen behind)."""
    rest, needle = FILE_SETTINGS[setting]
    for i, (what, text) in enumerate(BAD_FILES.items()):
        bad = tmp_path / f"bad{i}.yaml"
        if text is not None:
            bad.write_text(text)
        out = tmp_path / f"out{i}"
        result = cli_in_process("render", "--mesh", str(DEMO_MESH), "--out", str(out), *SMALL, *rest, setting, str(bad))
        assert result.returncode != 0, (setting, what)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and "error" in lines[0] and "Traceback" not in result.stderr, (setting, what, lines)
        assert needle in lines[0] or str(bad) in lines[0], (setting, what, lines[0])
        assert not out.exists(), (setting, what, sorted(p.name for p in out.rglob("*")))


def test_a_bad_imu_mount_writes_nothing(tmp_path):
    out = tmp_path / "out"
    not_rigid = ["2", *"0 0 0 0 1 0 0 0 0 1 0 0 0 0 1".split()]
    result = cli_in_process(
        "render", "--mesh", str(DEMO_MESH), "--out", str(out), *SMALL, *SEQUENCE, "--imu", "100",
        "--imu-extrinsics", *not_rigid,
    )  # fmt: skip
    assert_clean_error(result, "--imu-extrinsics (T_cam_from_imu) must be a rigid transform", out)
    assert not out.exists()


def test_unwritable_output_directory(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    result = cli_in_process("render", "--mesh", str(DEMO_MESH), "--n", "1", "--out", str(blocker / "sub"), *SMALL)
    assert_clean_error(result, "cannot write to output directory")
    result = cli_in_process("render", "--mesh", str(DEMO_MESH), "--n", "1", "--out", str(blocker), *SMALL)
    assert_clean_error(result, "not a directory")
    result = cli_in_process("render", "--mesh", str(DEMO_MESH), "--n", "1", "--out", "/proc/synthgen-test", *SMALL)
    assert_clean_error(result, "cannot write to output directory")


def test_foreign_directory_refused(tmp_path):
    out = tmp_path / "photos"
    out.mkdir()
    (out / "holiday.jpg").write_bytes(b"x")
    result = cli_in_process("render", "--mesh", str(DEMO_MESH), "--n", "1", "--out", str(out), *SMALL)
    assert_clean_error(result, "not empty and holds no synthgen dataset", out)
    assert sorted(p.name for p in out.iterdir()) == ["holiday.jpg"]


@pytest.mark.slow
def test_hopeless_mesh_exits_with_acceptance_rate(tmp_path):
    v, f = grid_terrain(6.0, 3)
    mesh = write_textured_obj(tmp_path / "tiny.obj", v, f, noise_texture(16))
    out = tmp_path / "out"
    result = run_cli(
        "render",
        "--mesh",
        str(mesh),
        "--n",
        "3",
        "--out",
        str(out),
        "--max-attempts",
        "200",
        "--altitude",
        "40",
        "51",
        *SMALL,
    )
    assert_clean_error(result, "0 of 200 candidates passed so far (0.00%)", out)
    # The directory stays (nothing a job wrote is deleted) but holds no sample, so a job with
    # settings that fit the mesh takes it over.
    assert not list(out.glob("shards/*")) and not list(out.glob(".synthgen/staging/*"))
    retry = run_cli(
        "render",
        "--mesh",
        str(mesh),
        "--n",
        "1",
        "--out",
        str(out),
        "--altitude",
        "1",
        "2",
        "--tilt",
        "0",
        "--quiet",
        *SMALL,
    )
    assert retry.returncode == 0, retry.stderr
    assert "held no samples yet; its settings (altitude, max_attempts, n, tilt) are replaced" in retry.stderr
    assert json.loads((out / "manifest.json").read_text())["num_samples"] == 1


@pytest.mark.slow
def test_render_quiet_blender_line_progress_and_report(tmp_path):
    out = tmp_path / "ds"
    result = run_cli("render", "--mesh", str(DEMO_MESH), "--n", "3", "--out", str(out), *SMALL)
    assert result.returncode == 0, result.stderr
    assert result.stdout == ""
    text = result.stderr
    assert "render: 3/3 accepted" in text  # not a TTY: plain progress lines
    assert "\r" not in text
    assert "altitude above ground" in text and "off-nadir" in text and "accepted" in text
    for chatter in ("Fra:", "Saved:", "Blender 5", "Read blend", "Cycles"):
        assert chatter not in text
    log = (out / ".synthgen" / "logs" / "blender.log").read_text()
    assert "Saved" in log or "Fra:" in log or "Time" in log
    assert json.loads((out / "manifest.json").read_text())["num_samples"] == 3


@pytest.mark.slow
def test_config_file_and_flags_win(tmp_path):
    cfg = tmp_path / "site.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "mesh": str(DEMO_MESH),
                "n": 2,
                "tilt": 5.0,
                "altitude": [10, 20],
                "width": 32,
                "height": 24,
                "shard-size": 7,
                "device": "cpu",
            }
        )
    )
    out = tmp_path / "ds"
    result = run_cli("render", "--config", str(cfg), "--out", str(out), "--tilt", "3", "--quiet")
    assert result.returncode == 0, result.stderr
    config = json.loads((out / "manifest.json").read_text())["config"]
    assert config["tilt"] == 3.0 and config["altitude"] == [10.0, 20.0] and config["shard_size"] == 7
    bad = tmp_path / "bad.yaml"
    bad.write_text("tilt: 5\nwarp_drive: on\n")
    assert_clean_error(run_cli("render", "--config", str(bad), "--out", str(tmp_path / "x")), "unknown setting")
    assert_clean_error(run_cli("render", "--config", str(tmp_path / "none.yaml")), "does not exist")
    assert_clean_error(run_cli("render", "--n", "3"), "missing required setting(s): --mesh, --out")


def test_dry_run_draws_poses_and_writes_no_dataset(tmp_path):
    out, png = tmp_path / "ds", tmp_path / "poses.png"
    result = cli_in_process(
        "render", "--mesh", str(DEMO_MESH), "--n", "40", "--out", str(out), "--dry-run", "--png", str(png)
    )
    assert result.returncode == 0, result.stderr
    assert "dry run: 40 poses" in result.stderr and "accepted" in result.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not out.exists()


@pytest.mark.slow
def test_camera_file_sets_intrinsics_and_flags_win(tmp_path):
    camchain = tmp_path / "camchain.yaml"
    camchain.write_text(
        "cam0:\n  camera_model: pinhole\n  intrinsics: [1000.0, 1000.0, 639.5, 479.5]\n"
        "  resolution: [1280, 960]\n  distortion_model: radtan\n"
        "  distortion_coeffs: [0, 0, 0, 0]\n"
    )
    out = tmp_path / "ds"
    result = run_cli(
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "1",
        "--out",
        str(out),
        "--camera",
        str(camchain),
        "--width",
        "64",
        "--quiet",
    )
    assert result.returncode == 0, result.stderr
    cam = json.loads((out / "manifest.json").read_text())["camera"]
    s = 64 / 1280  # by hand: pixel centres stay put, u' = (u + 0.5) s - 0.5
    assert (cam["width"], cam["height"]) == (64, 48)
    assert cam["K"] == [[1000 * s, 0, (639.5 + 0.5) * s - 0.5], [0, 1000 * s, (479.5 + 0.5) * s - 0.5], [0, 0, 1]]
    out2 = tmp_path / "ds2"
    result = run_cli(
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "1",
        "--out",
        str(out2),
        "--camera",
        str(camchain),
        "--width",
        "64",
        "--fx",
        "40",
        "--fy",
        "40",
        "--quiet",
    )
    assert result.returncode == 0, result.stderr
    assert json.loads((out2 / "manifest.json").read_text())["camera"]["K"][0][0] == 40.0


@pytest.mark.slow
def test_preset_intrinsics_at_another_size_warn(tmp_path):
    preset = REPO / "configs" / "rhone_validation_flight.yaml"
    out = tmp_path / "ds"
    result = run_cli(
        "render",
        "--config",
        str(preset),
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "1",
        "--out",
        str(out),
        "--width",
        "64",
        "--height",
        "48",
        "--device",
        "cpu",
        "--quiet",
    )
    assert result.returncode == 0, result.stderr
    assert "warning" in result.stderr and "fx, fy, cx, cy in pixels at 640x480" in result.stderr
    quiet = run_cli(
        "render",
        "--config",
        str(preset),
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "1",
        "--out",
        str(tmp_path / "ds2"),
        "--width",
        "64",
        "--height",
        "48",
        "--fx",
        "45",
        "--fy",
        "45",
        "--cx",
        "31.5",
        "--cy",
        "23.5",
        "--device",
        "cpu",
        "--quiet",
    )
    assert quiet.returncode == 0, quiet.stderr
    assert "warning" not in quiet.stderr


@pytest.mark.slow
def test_half_a_job_of_an_older_format_is_not_resumed_into_a_mixed_dataset(tmp_path):
    out = tmp_path / "old"
    args = ["render", "--mesh", str(DEMO_MESH), "--n", "2", "--shard-size", "1", "--out", str(out), *SMALL]
    assert run_cli(*args, "--quiet").returncode == 0
    (out / "manifest.json").unlink()
    settings = out / ".synthgen" / "settings.json"
    record = json.loads(settings.read_text())
    del record["format_version"]  # as synthgen wrote it before format 2
    settings.write_text(json.dumps(record))
    result = run_cli(*args)
    assert_clean_error(result, "holds a dataset made with other settings (format_version 1, this synthgen writes 2)")


@pytest.mark.slow
@pytest.mark.parametrize("device, backend", [("cuda", "CUDA"), ("optix", "OptiX")])
def test_a_gpu_backend_asked_for_and_missing_is_one_line(tmp_path, device, backend):
    done = run_cli(
        "render",
        "--mesh",
        str(DEMO_MESH),
        "--n",
        "1",
        "--width",
        "32",
        "--height",
        "24",
        "--device",
        device,
        "--out",
        str(tmp_path / "ds"),
    )
    if done.returncode == 0:
        pytest.skip(f"this machine has {backend}")
    last = done.stderr.strip().splitlines()[-1]
    assert done.returncode == 1 and f"--device {device}: Cycles finds no GPU ({device.upper()})" in last, done.stderr


def test_lazy_commands_match_their_modules():
    """The help lines ``synthgen --help`` shows without importing a command's module are the ones that
    module registers, and every lazy command is registered in full when asked for."""
    from synthgen.cli import LAZY_COMMANDS, build_parser

    full = build_parser()._subparsers._group_actions[0]  # type: ignore[union-attr]
    helps = {action.dest: action.help for action in full._choices_actions}
    for name, (_, help_line) in LAZY_COMMANDS.items():
        assert helps[name] == help_line, name
        one = build_parser([name, "--help"])._subparsers._group_actions[0]  # type: ignore[union-attr]
        assert one.choices[name].add_help, f"{name} was not registered in full"


def test_start_up_imports_nothing_heavy():
    """``synthgen --help`` and a render with bad settings import none of the heavy libraries, so every
    CLI run (and the tests that make hundreds of them) starts fast."""
    import subprocess
    import sys

    heavy = ["trimesh", "matplotlib", "torch", "rerun", "scipy", "bpy", "cv2"]
    code = (
        "import sys\nfrom synthgen.cli import main\n"
        "for argv in (['--help'], ['render', '--n', '0', '--mesh', 'm.obj', '--out', 'o']):\n"
        "    try:\n        main(argv)\n    except SystemExit:\n        pass\n"
        f"print(sorted(m for m in {heavy!r} if m in sys.modules))"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "[]", result.stdout
