"""The latency-lab CLI: version, one-line errors with exit codes, record and inspect."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings

import pytest
from helpers import one_line_error

from latency_lab import __version__
from latency_lab.cli import main

SYNTH = "synthetic://sway?amplitude_m=0.15&freq_hz=0.5&rate_hz=1000&duration_s=1"


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "latency_lab", *args], capture_output=True,
                          text=True, timeout=120)


def test_version_through_python_dash_m():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"latency-lab {__version__}"


@pytest.mark.parametrize("args", [
    ["--help"], ["simulate", "--help"], ["tracker", "--help"], ["tracker", "emulate", "--help"],
    ["tracker", "record", "--help"], ["demo", "--help"], ["bench", "--help"],
    ["tracker", "inspect", "--help"], ["analyze", "--help"], ["replay", "--help"],
    ["session", "--help"],
])
def test_every_subcommand_has_help(args, capsys):
    assert main(args) == 0
    assert "usage:" in capsys.readouterr().out


def test_usage_errors_are_one_line_exit_2(capsys):
    one_line_error(capsys, 2, ["tracker", "emulate", "--protocol", "hci"], "--pty", "--url")
    one_line_error(capsys, 2, ["frobnicate"], "invalid choice")
    one_line_error(capsys, 2, ["tracker", "record", "--source", SYNTH, "--duration", "x",
                                "--out", "a"], "--duration")


def test_unknown_scheme_lists_valid_ones(capsys, tmp_path):
    line = one_line_error(capsys, 2, ["tracker", "record", "--source", "ftp://x",
                                       "--duration", "1", "--out", str(tmp_path / "t.csv")],
                           "unknown source scheme", "synthetic://", "replay://", "serial://",
                           "loop://")
    assert not (tmp_path / "t.csv").exists()
    assert line.startswith("latency-lab: error:")


def test_missing_port_exit_2(capsys, tmp_path):
    one_line_error(capsys, 2, ["tracker", "record", "--source",
                                "serial:///dev/ttyNOPE9?protocol=hci", "--duration", "1",
                                "--out", str(tmp_path / "t.csv")], "/dev/ttyNOPE9",
                    "no such serial port")


@pytest.fixture(scope="module")
def trace_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "rec.trace.csv"
    assert main(["tracker", "record", "--source", SYNTH, "--duration", "0.5",
                 "--out", str(out)]) == 0
    return out


def test_record_then_inspect(trace_file, capsys):
    capsys.readouterr()
    assert main(["tracker", "inspect", str(trace_file), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["samples"] == 500 and s["complete"] and s["rate_hz"] == pytest.approx(1000)
    assert s["end"]["stats"]["ended"] == "duration"
    assert main(["tracker", "inspect", str(trace_file)]) == 0
    text = capsys.readouterr().out
    assert "1000.0 Hz measured" in text and "complete  yes" in text


def test_record_refuses_to_overwrite(trace_file, capsys):
    before = trace_file.read_bytes()
    one_line_error(capsys, 2, ["tracker", "record", "--source", SYNTH, "--duration", "0.1",
                                "--out", str(trace_file)], str(trace_file))
    assert trace_file.read_bytes() == before


@pytest.mark.parametrize(("mutate", "needle"), [
    (lambda ls: ls.__setitem__(9, ls[10]), ":11: t_ns does not increase (7000000 then 7000000)"),
    (lambda ls: ls.__setitem__(5, ls[5].rsplit(",", 1)[0] + ",nan"),
     ":6: non-finite value 'nan' (field 'right_z_m')"),
    (lambda ls: ls.__setitem__(7, ls[7][:20]), ":8: expected"),
    (lambda ls: ls.__setitem__(1, "#meta {"), ":2: #meta line is not valid JSON"),
])
def test_inspect_bad_traces_exit_2_naming_line_and_field(trace_file, tmp_path, capsys, mutate,
                                                         needle):
    lines = trace_file.read_text().split("\n")
    mutate(lines)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines))
    one_line_error(capsys, 2, ["tracker", "inspect", str(bad)], f"{bad}{needle}")


def test_inspect_truncated_trace(trace_file, tmp_path, capsys):
    text = trace_file.read_text()
    cut = tmp_path / "cut.csv"
    cut.write_text(text[: text.rindex("#end") - 5])
    one_line_error(capsys, 2, ["tracker", "inspect", str(cut)], "truncated last line")
    assert main(["tracker", "inspect", str(cut), "--allow-truncated"]) == 0
    assert "cut short" in capsys.readouterr().out


@pytest.mark.serial
def test_record_from_emulated_device_over_pty_and_disconnect_keeps_data(tmp_path, emulator):
    # Two seconds at 5 kHz before the device goes away: the recorder has 1.4 s to start (a
    # loaded machine's CLI start-up) and still catch more than 3000 frames.
    emu = emulator("--protocol", "stream", "--disconnect-after", "2.0")
    out = tmp_path / "dev.trace.csv"
    r = run("tracker", "record", "--source", f"serial://{emu.path}?protocol=stream",
            "--duration", "10", "--out", str(out))
    assert r.returncode == 1, r.stderr
    err = [ln for ln in r.stderr.splitlines() if ln.startswith("latency-lab:")]
    assert len(err) == 1 and "disconnected" in err[0] and "Traceback" not in r.stderr
    from tracker import read_trace

    tr = read_trace(out)
    assert tr.complete and tr.end["stats"]["ended"].startswith("disconnected")
    assert tr.end["stats"]["frames_lost"] == 0
    stats = emu.summary()
    assert stats["disconnected"]
    assert 3000 < len(tr.samples) <= min(stats["frames_sent"], 10001)


def test_demo_runs_the_study_and_writes_data_and_report(capsys, tmp_path):
    from analysis import load_data

    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--participants", "3"]) == 0
    text = capsys.readouterr().out
    assert "tracker: all checks passed" in text and "recovered" in text
    assert "paper" in text and "15.0" in text
    assert f"report: {out / 'report' / 'report.html'}" in text
    assert f"data:   {out / 'data'}" in text
    data = load_data(out / "data")  # the format of real sessions
    assert [s.participant for s in data.sessions] == ["S01", "S02", "S03"]
    main_rows = data.sessions[0].main
    # the JIT simulator measured each latency interval: injected latency plus its baseline
    gap = main_rows["measured_latency_ms"] - main_rows["latency_ms"]
    assert gap.between(0.1, 0.6).all()
    big = main_rows[main_rows["latency_ms"] >= 10]
    assert len(big) and (big["swim_latency_px"] > big["swim_reference_px"]).all()
    hdr = data.sessions[0].header["display"]
    assert hdr["mode"] == "simulated" and hdr["baseline_latency_ms"] > 0
    rep = out / "report"
    for f in ("report.html", "thresholds.csv", "figures/frame_strip.png",
              "figures/thresholds.png"):
        assert (rep / f).exists(), f
    assert "frame strip" in (rep / "report.html").read_text()
    # a rerun replaces the demo's own output; a foreign directory is refused
    assert main(["demo", "--out", str(out), "--participants", "2"]) == 0
    capsys.readouterr()
    assert len(load_data(out / "data").sessions) == 2
    other = tmp_path / "mine"
    other.mkdir()
    (other / "keep.txt").write_text("precious")
    one_line_error(capsys, 2, ["demo", "--out", str(other)],
                   "not the output of an earlier latency-lab demo", "--out", "--force")
    assert (other / "keep.txt").read_text() == "precious"
    # the demo's report names its data where it is, not the temporary folder it was made in
    assert f"`{out / 'data'}`" in (rep / "report.md").read_text()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_bench_quick_parser_json(capsys):
    assert main(["bench", "--quick", "--repeat", "1", "--only", "tracker.stream_parse",
                 "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    rows = [json.loads(ln) for ln in lines]  # one JSON object per line, nothing else
    assert len(rows) == 1 and rows[0]["name"] == "tracker.stream_parse"
    assert rows[0]["recovered_frames_exact"]
    assert rows[0]["damaged_counted"] == rows[0]["damaged_frames"]
    one_line_error(capsys, 2, ["bench", "--only", "nope"], "unknown benchmark")


@pytest.mark.slow
def test_bench_quick_renderer_rows(capsys):
    assert main(["bench", "--quick", "--repeat", "1", "--only", "renderer", "--json"]) == 0
    rows = [json.loads(ln) for ln in capsys.readouterr().out.strip().splitlines()]
    keys = {"name", "policy", "kernel", "seconds", "realtime_factor", "mpix_per_s", "error"}
    for r in rows:
        assert keys <= set(r)
        assert r["name"] in ("mono", "stereo")
        assert r["realtime_factor"] > 0 and r["seconds"] > 0
    kinds = {(r["name"], r["kernel"]) for r in rows if r["table"] == "kernels"}
    assert kinds == {("mono", "numba"), ("mono", "numpy"), ("stereo", "numba"),
                     ("stereo", "numpy")}
    assert all(r["bitexact_vs_numpy"] for r in rows if r["table"] == "kernels")
    assert {r["kernel"] for r in rows if r["table"] == "metrics"} == {"metrics-only", "numpy"}
    pol = {r["policy"]: r["error"] for r in rows if r["table"] == "policies"}
    assert pol["pixel"] == 0.0  # the truth against itself
    assert pol["scanline"] < pol["lines:48"] < pol["frame:0"] < pol["frame:2"]
    blend = {r["blend"]: r["error"] for r in rows if r["table"] == "blend"}
    assert blend["linear"] < blend["nearest"]


@pytest.mark.serial
def test_busy_port_exit_2(tmp_path, emulator):
    from tracker import SerialSource

    path = emulator("--protocol", "stream", "--duration", "20").path
    holder = SerialSource(path, protocol="stream")
    r = run("tracker", "record", "--source", f"serial://{path}?protocol=stream",
            "--duration", "1", "--out", str(tmp_path / "x.csv"))
    holder.close()
    assert r.returncode == 2
    assert r.stderr.strip() == (f"latency-lab: error: {path}: port is busy (opened by "
                                "another program)")
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.serial
def test_record_hci_device_then_inspect(tmp_path, capsys, emulator):
    path = emulator("--protocol", "hci", "--duration", "20").path
    out = tmp_path / "hci.trace.csv"
    assert main(["tracker", "record", "--source", f"serial://{path}?protocol=hci",
                 "--duration", "1.5", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["tracker", "inspect", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    # 14-byte packets at 115200 baud: 822.9 Hz nominal.
    assert s["nominal_rate_hz"] == pytest.approx(115200 / 140)
    assert 300 < s["rate_hz"] <= 830 and s["complete"]
    from tracker import read_trace

    tr = read_trace(out)
    assert tr.meta["device"]["model"] == "DX" and tr.meta["device"]["product_id"] == "MSCR"
    # The rig stored is the one read from the device (its DH parameters).
    assert tr.meta["rig"]["arm"]["name"] == "device:DX"


def test_simulate_writes_a_study_and_reports_the_group(tmp_path, capsys):
    assert main(["simulate", "--out", str(tmp_path / "d"), "--participants", "4", "--seed",
                 "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["sessions"]) == 4 and out["group"]["paper"]["mean_ms"] == 15.0
    assert (tmp_path / "d" / "sub-S01" / "ses-1" / "trials.csv").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text("[trial]\nisi = 1\n")
    one_line_error(capsys, 2, ["simulate", "--out", str(tmp_path / "e"), "--config", str(bad)],
                    "unknown key 'isi' in [trial]", str(bad))


def test_bench_out_writes_csv_and_run_time_against_error_plots(tmp_path, capsys):
    import csv

    assert main(["bench", "--quick", "--repeat", "1", "--only", "analysis.bootstrap_cost",
                 "--only", "analysis.psignifit", "--json", "--out", str(tmp_path)]) == 0
    rows = [json.loads(ln) for ln in capsys.readouterr().out.splitlines()]
    psig = [r for r in rows if r["name"] == "analysis.psignifit"]
    assert psig and all(r["goal_met"] and r["max_abs_diff_ms"] < 1.0 for r in psig)
    with open(tmp_path / "bench.csv", newline="") as fh:
        got = list(csv.DictReader(fh))
    assert len(got) == len(rows) and {r["name"] for r in got} == {
        "analysis.bootstrap_cost", "analysis.psignifit"}
    cost = [r for r in got if r["name"] == "analysis.bootstrap_cost"]
    assert float(cost[0]["ci_error_ms"]) > float(cost[-1]["ci_error_ms"])  # more samples
    assert (tmp_path / "analysis.bootstrap_cost.png").read_bytes()[:4] == b"\x89PNG"


def test_a_third_party_warning_is_one_line_on_stderr(monkeypatch, capsys):
    # A real numba warning: parallel=True on a function with nothing to parallelise gives a
    # NumbaPerformanceWarning of several lines, with a link, raw on stderr.
    import numba
    import numpy as np

    import latency_lab.commands.render as render_cmd

    def cmd(args):
        with warnings.catch_warnings():
            warnings.simplefilter("default")  # as outside pytest (which makes them errors)

            @numba.njit(parallel=True)
            def add_one(x):
                return x + 1

            add_one(1.0)  # a scalar: nothing to run in parallel
            add_one(np.int64(2))  # the same warning again: not printed twice
            warnings.warn("something odd\nwith detail", UserWarning, stacklevel=1)
        print("done")
        return 0

    monkeypatch.setattr(render_cmd, "_cmd", cmd)
    monkeypatch.delenv("LATENCY_LAB_DEBUG", raising=False)
    assert main(["render", "plain", "--out", "x"]) == 0
    out, err = capsys.readouterr()
    assert out == "done\n"
    lines = err.splitlines()
    assert len(lines) == 2, err
    assert lines[0].startswith("latency-lab: warning: NumbaPerformanceWarning: ")
    assert "(numba." in lines[0] and "more lines; LATENCY_LAB_DEBUG=1 shows them" in lines[0]
    assert lines[1] == ("latency-lab: warning: UserWarning: something odd (test_cli) "
                        "(+1 more lines; LATENCY_LAB_DEBUG=1 shows them)")
    # With LATENCY_LAB_DEBUG, warnings are left to Python's own display.
    monkeypatch.setenv("LATENCY_LAB_DEBUG", "1")
    shown = []
    monkeypatch.setattr(render_cmd, "_cmd", lambda args: shown.append(warnings.showwarning))
    before = warnings.showwarning
    assert main(["render", "plain", "--out", "x"]) == 0
    assert shown == [before]


def test_bench_only_takes_a_group_of_benchmarks():
    from latency_lab.commands.bench import BENCHMARKS, select_benchmarks

    assert select_benchmarks(None) == list(BENCHMARKS)
    tracker = select_benchmarks(["tracker"])
    assert tracker == [b for b in BENCHMARKS if b.startswith("tracker.")] and len(tracker) >= 4
    # A full name, then its group: each once, in the order named.
    assert select_benchmarks(["tracker.hci_parse", "tracker"])[0] == "tracker.hci_parse"
    assert len(select_benchmarks(["tracker.hci_parse", "tracker"])) == len(tracker)
    assert select_benchmarks(["renderer"]) == ["renderer"]
    from latency_lab.errors import CLIError
    with pytest.raises(CLIError, match=r"unknown benchmark 'track'.*or a group: .*tracker"):
        select_benchmarks(["track"])  # a prefix that is not a whole group name
