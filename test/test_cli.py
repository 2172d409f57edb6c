"""The ``ptpnet`` entry point as a whole: bad option values are usage errors named by argparse,
and failures of the files a verb reads and writes are one line on stderr, never a traceback."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ptpnet_core.cli import build_parser, main
from ptpnet_core.cli.output import print_json
from ptpnet_core.paths import config_dir

# Each verb with a --seed, with its other required arguments.
SEEDED = {
    "render": ["render", "--shoe", "sneaker_000", "--out", "r"],
    "plan": ["plan", "--shoe", "sneaker_000"],
    "capture": ["capture", "--shoe", "sneaker_000", "--out", "r"],
    "shoes show": ["shoes", "show", "sneaker_000", "--png", "s.png"],
    "demo": ["demo"],
    "eval": ["eval", "--model", "m"],
    "experiments": ["experiments", "1"],
    "bench": ["bench", "plan"],
    "cell": ["cell"],
}


def usage_error(argv: list[str], capsys) -> str:
    """The stderr of ``ptpnet ARGV``, which must stop in argparse with exit code 2."""
    with pytest.raises(SystemExit) as stop:
        main(argv)
    assert stop.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("verb", sorted(SEEDED))
def test_a_negative_seed_is_a_usage_error_of_every_verb(verb, capsys):
    err = usage_error([*SEEDED[verb], "--seed", "-1"], capsys)
    assert "usage: ptpnet" in err
    assert "argument --seed: must be an integer >= 0, got -1" in err
    assert "Traceback" not in err
    assert usage_error([*SEEDED[verb], "--seed", "x"], capsys).endswith(
        "argument --seed: must be an integer, got 'x'\n")
    assert build_parser().parse_args([*SEEDED[verb], "--seed", "0"]).seed == 0


@pytest.mark.parametrize("target", ["plan", "render", "motion", "inference", "refine",
                                    "completion", "latency"])
def test_bench_refuses_a_count_below_one_and_keeps_none_for_the_default(target, capsys):
    for n in ("0", "-3"):
        err = usage_error(["bench", target, "--n", n], capsys)
        assert f"argument --n: must be an integer >= 1, got {n}" in err
    assert build_parser().parse_args(["bench", target]).n is None
    assert build_parser().parse_args(["bench", target, "--n", "1"]).n == 1


def test_an_output_path_that_is_a_file_is_one_line_naming_it(tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    assert main(["render", "--shoe", "sneaker_000", "--out", str(afile)]) == 2
    assert capsys.readouterr().err == f"ptpnet render: error: File exists: '{afile}'\n"
    assert main(["shoes", "make", "sneaker_000", "--out", str(afile)]) == 2
    assert capsys.readouterr().err == \
        f"ptpnet shoes: error: Not a directory: '{afile / 'sneaker_000'}'\n"


def test_a_cache_folder_that_cannot_be_made_is_one_line_naming_it(tmp_path, monkeypatch, capsys):
    afile = tmp_path / "afile"
    afile.write_text("")
    monkeypatch.setenv("PTPNET_CACHE_DIR", str(afile / "cache"))
    assert main(["plan", "--shoe", "sneaker_000"]) == 2
    assert capsys.readouterr().err == \
        f"ptpnet plan: error: Not a directory: '{afile / 'cache' / 'sdf'}'\n"


@pytest.mark.parametrize(("raised", "message"), [
    (IsADirectoryError(21, "Is a directory", "/tmp"), "Is a directory: '/tmp'"),
    (PermissionError(13, "Permission denied", "a", None, "b"), "Permission denied: 'a' -> 'b'"),
    (OSError(28, "No space left on device"), "No space left on device"),
    (OSError("could not write out.png"), "could not write out.png"),
])
def test_an_os_error_of_a_verb_is_one_line_with_exit_code_2(raised, message, monkeypatch,
                                                            capsys):
    from ptpnet_core.cli import plan

    def fail(args):
        raise raised

    monkeypatch.setattr(plan, "run", fail)
    assert main(["plan", "--shoe", "sneaker_000"]) == 2
    assert capsys.readouterr().err == f"ptpnet plan: error: {message}\n"


def test_a_broken_pipe_still_ends_quietly(monkeypatch, capsys):
    import sys

    from ptpnet_core.cli import plan

    def fail(args):
        raise BrokenPipeError(32, "Broken pipe")

    closed = []
    monkeypatch.setattr(plan, "run", fail)
    monkeypatch.setattr(sys.stderr, "close", lambda: closed.append(True))
    assert main(["plan", "--shoe", "sneaker_000"]) == 0
    assert closed == [True] and capsys.readouterr().err == ""


@pytest.mark.parametrize("verb", [["plan", "--shoe", "sneaker_000"],
                                  ["shoes", "show", "sneaker_000"]])
def test_a_png_path_that_cannot_be_written_is_refused_before_any_work(verb, tmp_path, capsys):
    no_suffix = tmp_path / "out_noext"
    err = usage_error([*verb, "--png", str(no_suffix)], capsys)
    assert f"argument --png: '{no_suffix}' does not end in an image extension (.png, .jpg" in err
    err = usage_error([*verb, "--png", str(tmp_path)], capsys)
    assert f"argument --png: '{tmp_path}' is a directory, expected an image file name" in err
    assert not no_suffix.exists()
    for name in ("sheet.png", "sheet.JPG", "new/sheet.webp"):
        assert build_parser().parse_args([*verb, "--png", str(tmp_path / name)]).png == \
            tmp_path / name


def _strict_json(text: str):
    """``text`` parsed as JSON by a parser that, like strict ones, refuses NaN and Infinity."""
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_print_json_writes_non_finite_floats_as_null_at_any_depth(capsys):
    print_json({"nan": math.nan, "inf": -math.inf, "fine": 1.5, "n": 3, "ok": True,
                "nested": [{"a": (math.nan, 2.0)}, [math.inf]],
                "np_scalar": np.float32("nan"), "np_int": np.int64(4),
                "array": np.array([[1.0, np.nan], [np.inf, 2.0]])})
    assert _strict_json(capsys.readouterr().out) == {
        "nan": None, "inf": None, "fine": 1.5, "n": 3, "ok": True,
        "nested": [{"a": [None, 2.0]}, [None]], "np_scalar": None, "np_int": 4,
        "array": [[1.0, None], [None, 2.0]]}
    with pytest.raises(TypeError, match="cannot write object as JSON"):
        print_json({"thing": object()})


def test_a_failed_plan_prints_strict_json(tmp_path, capsys):
    planner = (config_dir() / "planner.yaml").read_text()
    assert "\nmax_iterations: 20000\n" in planner
    config = tmp_path / "planner.yaml"
    config.write_text(planner.replace("\nmax_iterations: 20000\n", "\nmax_iterations: 1\n"))
    assert main(["plan", "--shoe", "sneaker_000", "--config", str(config), "--json"]) == 1
    plan = _strict_json(capsys.readouterr().out)
    assert plan["status"] != "success" and plan["placement_clearance_m"] is None


def test_a_contact_sheet_opencv_cannot_write_is_an_error_naming_the_path(tmp_path,
                                                                          monkeypatch):
    """``cv2.imwrite`` reports a failure only by returning False; ``ptpnet demo`` writes a
    sheet per shoe, and one that is not written must not be reported as written."""
    from ptpnet_core import contact_sheet

    monkeypatch.setattr(contact_sheet, "shoe_sheet",
                        lambda shoe, seed: np.zeros((8, 8, 3), dtype=np.uint8))
    taken = tmp_path / "sneaker_000.png"
    taken.mkdir()  # a folder where the sheet should go
    with pytest.raises(OSError, match=f"could not write the contact sheet to {taken}"):
        contact_sheet.write_shoe_sheet(None, taken)
    written = contact_sheet.write_shoe_sheet(None, tmp_path / "new" / "pump_000.png")
    assert written.is_file() and written.stat().st_size > 0


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--timeout", "nan", "must be a finite number, got nan"),
    ("--timeout", "0", "must be a number > 0, got 0"),
    ("--startup-timeout", "inf", "must be a finite number, got inf"),
    ("--startup-timeout", "soon", "must be a number, got 'soon'"),
    ("--picks", "-1", "must be an integer >= 0, got -1"),
    ("--domain-id", "233", "must be a ROS domain id in [0, 232], got 233"),
    ("--domain-id", "-1", "must be a ROS domain id in [0, 232], got -1"),
])
def test_the_cell_refuses_unbounded_waits_and_impossible_counts_before_starting(
        option, value, message, capsys):
    """A NaN deadline never passes: ``--startup-timeout nan`` would wait for a node that never
    comes up for good. Refused before any node is started."""
    err = usage_error(["cell", option, value], capsys)
    assert f"argument {option}: {message}" in err
    args = build_parser().parse_args(["cell", "--timeout", "2.5", "--picks", "0",
                                      "--domain-id", "232"])
    assert (args.timeout, args.picks, args.domain_id) == (2.5, 0, 232)


@pytest.mark.parametrize(("option", "value", "message"), [
    ("--fps", "0", "must be a number > 0, got 0"),
    ("--fps", "nan", "must be a finite number, got nan"),
    ("--frames", "0", "must be an integer >= 1, got 0"),
    ("--executions", "-2", "must be an integer >= 0, got -2"),
    ("--stop-after-s", "-0.1", "must be a number >= 0, got -0.1"),
    ("--startup-timeout", "nan", "must be a finite number, got nan"),
    ("--domain-id", "500", "must be a ROS domain id in [0, 232], got 500"),
])
def test_the_latency_bench_refuses_bad_rates_counts_and_waits(option, value, message, capsys):
    import argparse

    from ptpnet_ros.latency_bench import add_arguments

    parser = argparse.ArgumentParser(prog="latency_bench")
    add_arguments(parser)
    with pytest.raises(SystemExit) as stop:
        parser.parse_args([option, value])
    assert stop.value.code == 2
    assert f"argument {option}: {message}" in capsys.readouterr().err
    args = parser.parse_args(["--stop-after-s", "0", "--executions", "0"])
    assert (args.stop_after_s, args.executions, args.fps) == (0.0, 0, 30.0)


def test_pick_relays_its_options_to_the_ros_client_unchanged(capsys):
    """``ptpnet pick`` runs ``python -m ptpnet_ros.call`` with :func:`to_argv` of its options,
    which the client parses back into the same values; bad values stop in argparse."""
    import argparse

    from ptpnet_core.cli.pick import add_arguments, to_argv

    args = build_parser().parse_args(["pick", "--plan", "--reset", "--timeout", "30",
                                      "--service-wait", "2.5", "--domain-id", "42", "--json",
                                      "--namespace", "/cell2/"])
    assert args.namespace == "/cell2"
    client = argparse.ArgumentParser()
    add_arguments(client)
    again = client.parse_args(to_argv(args))
    for name in ("plan", "reset", "timeout", "service_wait", "domain_id", "json", "namespace"):
        assert getattr(again, name) == getattr(args, name), name
    defaults = client.parse_args(to_argv(build_parser().parse_args(["pick"])))
    assert (defaults.plan, defaults.reset, defaults.domain_id) == (False, False, None)
    assert defaults.namespace == "/"
    for bad in ("cell2", "/cell 2", "/2cell", "//"):
        err = usage_error(["pick", "--namespace", bad], capsys)
        assert f"argument --namespace: must be an absolute ROS namespace such as /cell2, got " \
               f"{bad!r}" in err
    err = usage_error(["pick", "--service-wait", "nan"], capsys)
    assert "argument --service-wait: must be a finite number, got nan" in err
    err = usage_error(["pick", "--domain-id", "300"], capsys)
    assert "argument --domain-id: must be a ROS domain id in [0, 232], got 300" in err


@pytest.mark.parametrize(("value", "expected"), [("", 0), ("  ", 0), ("7", 7), ("232", 232),
                                                 ("233", None), ("-1", None), ("x", None)])
def test_the_default_domain_is_ros_domain_id_as_rclpy_reads_it(value, expected, monkeypatch):
    from ptpnet_ros.call import default_domain_id

    monkeypatch.setenv("ROS_DOMAIN_ID", value)
    if expected is None:
        with pytest.raises(ValueError, match="ROS_DOMAIN_ID must be an integer in"):
            default_domain_id()
    else:
        assert default_domain_id() == expected
    monkeypatch.delenv("ROS_DOMAIN_ID")
    assert default_domain_id() == 0


def test_cell_relays_every_option_to_its_runner_unchanged():
    """``ptpnet cell`` starts ``python -m ptpnet_ros.cell`` with :func:`to_argv` of its
    options: a flag it forgot would silently not reach the runner."""
    import argparse

    from ptpnet_core.cli.cell import add_arguments, to_argv

    argv = ["cell", "--picks", "3", "--seed", "4", "--json", "--serve", "--timeout", "9",
            "--startup-timeout", "8", "--log-dir", "L", "--ptpnet-model", "p.pt",
            "--unet-model", "u.pt", "--without", "sim_arm", "--param", "sim_camera:fps:=10.0",
            "--domain-id", "5"]
    args = build_parser().parse_args(argv)
    runner = argparse.ArgumentParser()
    add_arguments(runner)
    again = vars(runner.parse_args(to_argv(args)))
    given = {key: value for key, value in vars(args).items() if key in again}
    assert again == given and set(again) <= set(vars(args))
