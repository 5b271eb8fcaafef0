"""Motion-capture CSV logs -> translation window -> table; PNG plots."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pybuzz.analysis import (Cooperation, FlightLog, flight_cooperation, load_csv, markdown_table,
                             table_from_logs, translation_window, write_csv)
from pybuzz.analysis.plots import deviation_plot, trajectory_plot

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def synthetic_flight(rho: float, seed: int, hover: float = 3.0, cruise: float = 7.0,
                     rate: float = 100.0) -> FlightLog:
    """Take-off/hover for ``hover`` s, then a constant-velocity translation of
    ``cruise`` s with shared + independent disturbances (correlation ``rho``)."""
    rng = np.random.default_rng(seed)
    n_h, n_c = int(hover * rate), int(cruise * rate)
    t = np.arange(n_h + n_c) / rate
    base = np.array([[0.0, 0.2], [-0.173, -0.1], [0.173, -0.1]])
    pos = np.zeros((t.size, 3, 3))
    pos[:, :, :2] = base
    pos[:, :, 2] = 0.8
    tc = np.clip(t - hover, 0.0, None)
    pos[:, :, 0] += 0.25 * tc[:, None]
    for ax in (0, 1):
        s = rng.standard_normal(t.size) * math.sqrt(rho)
        e = rng.standard_normal((t.size, 3)) * math.sqrt(1 - rho)
        pos[:, :, ax] += 0.005 * (s[:, None] + e)
    return FlightLog(t, pos, ["cf1", "cf2", "cf3"])


def test_csv_round_trip_and_format(tmp_path: Path) -> None:
    f = synthetic_flight(0.5, 1, hover=1.0, cruise=1.0)
    p = tmp_path / "flight.csv"
    write_csv(p, f)
    lines = p.read_text().splitlines()
    assert lines[0] == "time,robot,x,y,z"
    assert lines[1] == "0.000000,cf1,{:.6f},{:.6f},0.800000".format(*f.positions[0, 0, :2])
    g = load_csv(p)
    assert g.robots == ["cf1", "cf2", "cf3"]
    assert g.t == pytest.approx(f.t, abs=1e-6)
    assert g.positions == pytest.approx(f.positions, abs=1e-6)


def test_load_csv_resamples_unaligned_robots(tmp_path: Path) -> None:
    p = tmp_path / "log.csv"
    rows = ["# Optitrack export", "z,x,robot,time,y,extra"]
    for k in range(11):
        t = 0.1 * k
        rows.append(f"1.0,{t:.3f},a,{t:.3f},0.0,7")
        rows.append(f"1.0,{2 * (t + 0.05):.3f},b,{t + 0.05:.3f},1.0,7")
    p.write_text("\n".join(rows) + "\n")
    g = load_csv(p)
    # common grid: robot a's times inside b's range [0.05, 1.05]
    assert g.t == pytest.approx([0.1 * k for k in range(1, 11)])
    assert g.positions[:, 0, 0] == pytest.approx(g.t)
    assert g.positions[:, 1, 0] == pytest.approx(2 * g.t)  # interpolated on b's line
    assert g.positions[:, 1, 1] == pytest.approx(1.0)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,robot,x,y\n0,a,1,2\n")
    with pytest.raises(ValueError, match=r"missing column\(s\) z; expected header with time,robot,x,y,z"):
        load_csv(bad)
    bad.write_text("time,robot,x,y,z\n0,a,1,oops,3\n")
    with pytest.raises(ValueError, match="bad number in data row 1"):
        load_csv(bad)


def test_translation_window_finds_the_cruise() -> None:
    f = synthetic_flight(0.5, 2)
    start = translation_window(f, 7.0)
    assert start == pytest.approx(3.0, abs=0.1)
    with pytest.raises(ValueError, match="shorter than the 7.0 s window"):
        translation_window(f.window(0.0, 5.0), 7.0)
    with pytest.raises(ValueError, match="height constraint"):
        translation_window(f, 7.0, min_height=1.0)


def test_logs_to_table(tmp_path: Path) -> None:
    paths = {}
    for name, rho in (("No Fabric", 0.0), ("Spring-Damper", 0.6)):
        paths[name] = []
        for k in range(2):
            p = tmp_path / f"{name.replace(' ', '_')}_{k}.csv"
            write_csv(p, synthetic_flight(rho, 10 + k + int(10 * rho)))
            paths[name].append(p)
    res = table_from_logs(paths)
    assert list(res) == ["No Fabric", "Spring-Damper"]
    for name, rho in (("No Fabric", 0.0), ("Spring-Damper", 0.6)):
        for c in res[name]:
            tol = 4 * (1 - rho ** 2) / math.sqrt(700 - 3)
            assert c.rho_x == pytest.approx(rho, abs=tol)
            assert c.rho_y == pytest.approx(rho, abs=tol)
    md = markdown_table(res)
    assert md.splitlines()[0] == "| Condition | ρ̄x | ρ̄y | (ρ̄x + ρ̄y)/2 |"
    assert "- Spring-Damper: μ = " in md
    direct = flight_cooperation(load_csv(paths["Spring-Damper"][0]), start=3.0)
    assert isinstance(direct, Cooperation)


def test_plots_write_png(tmp_path: Path) -> None:
    f = synthetic_flight(0.5, 3).window(3.0, 7.0)
    p1 = tmp_path / "traj.png"
    p2 = tmp_path / "dev_x.png"
    trajectory_plot(f.t, f.positions, p1, robots=f.robots, title="Spring-damper")
    deviation_plot(f.t, f.positions, p2, axis=0, robots=f.robots)
    for p in (p1, p2):
        data = p.read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 5000


def test_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pybuzz.analysis.__main__ import main

    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    write_csv(a, synthetic_flight(0.0, 21))
    write_csv(b, synthetic_flight(0.6, 22))
    out_csv = tmp_path / "t.csv"
    rc = main(["-c", "No Fabric", str(a), "-c", "Spring-Damper", str(b), str(a),
               "--csv", str(out_csv), "--plots", str(tmp_path / "fig")])
    assert rc == 0
    md = capsys.readouterr().out.splitlines()
    assert md[0] == "| Condition | ρ̄x | ρ̄y | (ρ̄x + ρ̄y)/2 |"
    assert md[2].startswith("| No Fabric | ") and md[3].startswith("| Spring-Damper | ")
    assert md[4].startswith("|  | ")
    assert out_csv.read_text().splitlines()[0] == "condition,flight,rho_x,rho_y,rho_mean"
    figs = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert figs == ["No_Fabric_1_deviation_x.png", "No_Fabric_1_deviation_y.png",
                    "No_Fabric_1_trajectory.png", "Spring-Damper_1_deviation_x.png",
                    "Spring-Damper_1_deviation_y.png", "Spring-Damper_1_trajectory.png",
                    "Spring-Damper_2_deviation_x.png", "Spring-Damper_2_deviation_y.png",
                    "Spring-Damper_2_trajectory.png"]
    assert main(["-c", "X", str(tmp_path / "missing.csv")]) == 1
    assert capsys.readouterr().err == (f"python -m pybuzz.analysis: {tmp_path / 'missing.csv'}: "
                                       "No such file or directory\n")


def test_command_line_window(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--window START,END`` analyses that window (as ``pybuzz experiment fabric`` does)."""
    from pybuzz.analysis.__main__ import main
    from pybuzz.analysis.tables import markdown_table

    a = tmp_path / "a.csv"
    write_csv(a, synthetic_flight(0.6, 23))
    assert main(["-c", "SD", str(a), "--window", "3,10"]) == 0
    expected = markdown_table({"SD": [flight_cooperation(load_csv(a), 3.0, 7.0)]})
    assert capsys.readouterr().out == expected
    with pytest.raises(SystemExit):
        main(["-c", "SD", str(a), "--window", "10,3"])
    assert capsys.readouterr().err == (
        "python -m pybuzz.analysis: argument --window: expected 0 <= START < END, got '10,3' "
        "(see 'python -m pybuzz.analysis --help')\n")
