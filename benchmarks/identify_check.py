"""Does ``runbot sim identify`` predict robots it has not seen? For each hidden robot: calibrate
it in the simulated jig, record the protocol with that calibration (the commands
``runbot sim identify --protocol --board 'sim://?robot=N'`` prints), identify, then predict
runs that were not part of the identification (tracks #1–#5 at w > 0, 60 s) with the fitted
physics and with robot 0's (the baseline), each wired as the measured calibration says, as a
lab's simulator would be, against the hidden robot itself; same seeds, same IM (the shipped
one).

    .venv/bin/python benchmarks/identify_check.py                  # robots 26–30, 21–25, 11–20
    .venv/bin/python benchmarks/identify_check.py --robots 3 --iterations 1 --no-docs
    .venv/bin/python benchmarks/identify_check.py --robots 3 --walks 1,2,3,4 --no-docs
    .venv/bin/python benchmarks/identify_check.py --tables-only --spread 4 --robots 26,27,28,29,30

writes the results between the markers of docs/identification.md (and all numbers as JSON in
the work folder, default /tmp/identify-check).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from runbot_hw.experiment.identify import DETERMINED, calibrate_command, protocol_commands

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "identification.md"
BEGIN, END = "<!-- identify_check: begin -->", "<!-- identify_check: end -->"
PREDICTIONS = (("1", 0.05, 101), ("2", 0.1, 102), ("3", 0.15, 103), ("4", 0.1, 104),
               ("5", 0.05, 105))
"""(track, w, seed) of the predicted runs, chosen before any result was seen."""
LEAN_DEG = 5.0
SPEED_SHARE = 0.10


def runbot(argv: list[str], cwd: Path) -> str:
    """One ``runbot`` command as a user types it (the venv's), its stdout."""
    exe = str(Path(sys.executable).with_name("runbot"))
    done = subprocess.run([exe, *argv], cwd=cwd, capture_output=True, text=True, check=False)
    if done.returncode:
        raise SystemExit(f"runbot {shlex.join(argv)}: exit {done.returncode}: "
                         f"{done.stderr.strip()}")
    return done.stdout


def record(robot: int, folder: Path, walks: list[int] | None = None) -> None:
    """Calibrate in the jig, then the protocol's walks (``walks``: their numbers, from 1;
    default all) with that calibration."""
    if glob.glob(str(folder / "logs" / "identify" / "*.mcap")):
        raise SystemExit(f"{folder}: holds the logs of an earlier check, which identify would "
                         "read with the new ones; give another --work")
    (folder / "logs").mkdir(parents=True, exist_ok=True)
    runbot(shlex.split(calibrate_command(f"sim://?robot={robot}"))[1:], folder)
    commands = protocol_commands(f"sim://?robot={robot}")
    chosen = [commands[i - 1] for i in walks] if walks else commands
    with ProcessPoolExecutor(2) as pool:
        list(pool.map(runbot, [shlex.split(c)[1:] for c in chosen], [folder] * len(chosen)))


def identify(folder: Path, iterations: int) -> dict[str, Any]:
    """``runbot sim identify`` on the protocol's logs, timed, with the load around it."""
    logs = sorted(glob.glob(str(folder / "logs" / "identify" / "*.mcap")))
    load0 = os.getloadavg()[0]
    t0 = time.monotonic()
    runbot(["sim", "identify", *logs, "-o", "robot-physics.yaml", "--plot", "identify.png",
            "--iterations", str(iterations)], folder)
    seconds = time.monotonic() - t0
    report = json.loads((folder / "robot-physics.report.json").read_text())
    return {"seconds": seconds, "load": [load0, os.getloadavg()[0]],
            "cost_robot0": report["cost_robot0"], "cost_fitted": report["cost_fitted"],
            "determined": determined(report), "fitted": len(report["parameters"])}


def determined(report: dict[str, Any]) -> list[str]:
    """The parameters the logs determine (identify.DETERMINED), from the intervals."""
    return [n for n, p in report["parameters"].items()
            if (p["ci95"][1] - p["ci95"][0]) / 2 < DETERMINED * (p["search"][1] - p["search"][0])]


def predict(job: tuple[int, str, str, float, int, str]) -> dict[str, Any]:
    """One 60 s run: the hidden robot itself (``truth``), or the simulator wired as the
    measured calibration says with the fitted physics or robot 0's."""
    from runbot_hw.config.run_config import load_config
    from runbot_hw.experiment.trial import run_trial

    robot, which, folder, w, seed, track = job
    config = load_config(None).replace(calibration=Path(folder) / "robot.yaml", w=w)
    physics = {"fitted": str(Path(folder) / "robot-physics.yaml"), "robot0": "robot0"}
    options = {"robot": robot} if which == "truth" else {"physics": physics[which]}
    r = run_trial(config, track=track, seed=seed, duration_s=60.0, log=False,
                  board_options=options, wired=which != "truth")
    return {"robot": robot, "model": which, "track": track, "w": w, "seed": seed,
            "reached": r.outcome.reached_end, "verdict": r.outcome.verdict(),
            "speed": r.outcome.mean_speed_mps, "lean": float(np.mean(r.series.ubc_deg))}


def compare(rows: list[dict[str, Any]]) -> dict[str, dict[str, int]]:
    """Per model: runs whose outcome agrees with the robot's, whose mean lean is within
    LEAN_DEG and whose speed within SPEED_SHARE."""
    truth = {(r["track"], r["seed"]): r for r in rows if r["model"] == "truth"}
    out: dict[str, dict[str, int]] = {}
    for model in ("fitted", "robot0"):
        mine = [r for r in rows if r["model"] == model]
        t = [truth[(r["track"], r["seed"])] for r in mine]
        out[model] = {
            "outcome": sum(a["reached"] == b["reached"] for a, b in zip(mine, t)),
            "lean": sum(abs(a["lean"] - b["lean"]) <= LEAN_DEG for a, b in zip(mine, t)),
            "speed": sum(abs(a["speed"] - b["speed"]) <= SPEED_SHARE * b["speed"]
                         for a, b in zip(mine, t)),
        }
    return out


def markdown(results: list[dict[str, Any]]) -> str:
    """The results as the tables docs/identification.md shows."""
    lines = ["| robot | identify (s) | load before/after | cost robot 0 → fitted | "
             "determined | fitted: outcome / lean ±5° / speed ±10 % | "
             "robot 0: outcome / lean / speed |", "|---|---|---|---|---|---|---|"]
    for r in results:
        f, b, i = r["score"]["fitted"], r["score"]["robot0"], r["identify"]
        lines.append(
            f"| {r['robot']} | {i['seconds']:.0f} | {i['load'][0]:.1f} / {i['load'][1]:.1f} | "
            f"{i['cost_robot0']:.0f} → {i['cost_fitted']:.0f} | "
            f"{len(i['determined'])} of {i['fitted']} | "
            f"{f['outcome']}/5, {f['lean']}/5, {f['speed']}/5 | "
            f"{b['outcome']}/5, {b['lean']}/5, {b['speed']}/5 |")
    lines += ["", "The parameters each robot's logs determined (95 % interval narrower than "
              "the search range):", ""]
    lines += [f"- robot {r['robot']}: {', '.join(r['identify']['determined']) or 'none'}"
              for r in results]
    lines += ["", "Each run (track, w, seed): the robot's outcome, mean UBC lean and speed; "
              "then the fitted simulator's and robot 0's:", "",
              "| robot | run | robot: outcome, lean, speed | fitted | robot 0 |",
              "|---|---|---|---|---|"]
    for r in results:
        by = {(x["model"], x["track"]): x for x in r["rows"]}
        for track, w, seed in PREDICTIONS:
            cells = [by[(m, track)] for m in ("truth", "fitted", "robot0")]
            text = [f"{'G' if c['reached'] else 'fell'}, {c['lean']:.0f}°, {c['speed']:.3f}"
                    for c in cells]
            lines.append(f"| {r['robot']} | #{track}, w {w:g}, seed {seed} | "
                         + " | ".join(text) + " |")
    return "\n".join(lines + spread_markdown(results))


def spread(result: dict[str, Any], work: Path, extra: int) -> list[dict[str, Any]]:
    """The robot itself on ``extra`` more seeds of each predicted run (seed + 100, + 200, …):
    how much one run of it says, against which the prediction is judged."""
    robot, folder = result["robot"], str(work / f"robot{result['robot']}")
    jobs = [(robot, "truth", folder, w, seed + 100 * i, track)
            for track, w, seed in PREDICTIONS for i in range(1, extra + 1)]
    with ProcessPoolExecutor(2) as pool:
        return list(pool.map(predict, jobs))


def spread_markdown(results: list[dict[str, Any]]) -> list[str]:
    """The robot's own spread over seeds, for the results that have it."""
    spread = [r for r in results if r.get("spread")]
    if not spread:
        return []
    n = 1 + len(spread[0]["spread"]) // len(PREDICTIONS)
    lines = ["", f"The robot itself over {n} seeds of each run (the run's seed, then + 100, "
             "+ 200, …): how often it reached G, the range of its mean lean and speed; then "
             "the fitted simulator's run (on the run's seed, as above):", "",
             f"| robot | run | robot over {n} seeds: G, lean, speed | fitted |",
             "|---|---|---|---|"]
    for r in spread:
        by = {(x["model"], x["track"]): x for x in r["rows"]}
        for track, w, _seed in PREDICTIONS:
            runs = [by[("truth", track)]] + [x for x in r["spread"] if x["track"] == track]
            lean, speed = [x["lean"] for x in runs], [x["speed"] for x in runs]
            f = by[("fitted", track)]
            lines.append(
                f"| {r['robot']} | #{track}, w {w:g} | {sum(x['reached'] for x in runs)} of "
                f"{len(runs)} G, {min(lean):.0f}–{max(lean):.0f}°, {min(speed):.3f}–"
                f"{max(speed):.3f} | {'G' if f['reached'] else 'fell'}, {f['lean']:.0f}°, "
                f"{f['speed']:.3f} |")
    return lines


def check_robot(robot: int, work: Path, iterations: int,
                walks: list[int] | None = None) -> dict[str, Any]:
    folder = work / f"robot{robot}"
    record(robot, folder, walks)
    found = identify(folder, iterations)
    jobs = [(robot, which, str(folder), w, seed, track)
            for track, w, seed in PREDICTIONS for which in ("truth", "fitted", "robot0")]
    with ProcessPoolExecutor(2) as pool:
        rows = list(pool.map(predict, jobs))
    return {"robot": robot, "identify": found, "rows": rows, "score": compare(rows)}


def write_doc(text: str) -> None:
    doc = DOC.read_text(encoding="utf-8")
    head, _, rest = doc.partition(BEGIN)
    _, _, tail = rest.partition(END)
    DOC.write_text(f"{head}{BEGIN}\n{text}\n{END}{tail}", encoding="utf-8")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots",
                        default="26,27,28,29,30,21,22,23,24,25,11,12,13,14,15,16,17,18,19,20",
                        help="the hidden robots, in the tables' order (default: the held-out "
                        "set 26–30, then 21–25 and 11–20)")
    parser.add_argument("--iterations", type=int, default=8)
    parser.add_argument("--work", type=Path, default=Path("/tmp/identify-check"))
    parser.add_argument("--walks", help="record only these of the protocol's walks, by "
                        "number (e.g. 1,2,3,4: which walks the prediction needs)")
    parser.add_argument("--no-docs", action="store_true")
    parser.add_argument("--resume", action="store_true",
                        help="keep the work folder's results and check only the robots "
                        "not in them (an interrupted check goes on)")
    parser.add_argument("--tables-only", action="store_true",
                        help="write the tables again from the work folder's results")
    parser.add_argument("--spread", type=int, default=0, metavar="K",
                        help="also run each of --robots' robots itself on K more seeds of "
                        "each predicted run (with --tables-only: on the work folder's "
                        "results), and show its spread")
    args = parser.parse_args()
    if args.tables_only:
        results = json.loads((args.work / "results.json").read_text())
    else:
        saved = args.work / "results.json"
        results = json.loads(saved.read_text()) if args.resume and saved.exists() else []
        done = {r["robot"] for r in results}
        for robot in (int(n) for n in args.robots.split(",")):
            if robot in done:
                continue
            unfinished = args.work / f"robot{robot}"
            if args.resume and unfinished.exists():  # its check did not finish: again
                print(f"robot {robot}: its unfinished check is done again", flush=True)
                shutil.rmtree(unfinished)
            walks = [int(n) for n in args.walks.split(",")] if args.walks else None
            results.append(check_robot(robot, args.work, args.iterations, walks))
            print(f"robot {robot}: {results[-1]['identify']} {results[-1]['score']}",
                  flush=True)
            # after each robot: an interrupted check keeps what it has (--tables-only)
            (args.work / "results.json").write_text(json.dumps(results, indent=1))
    if args.spread:
        chosen = {int(n) for n in args.robots.split(",")}
        for r in results:
            if r["robot"] in chosen:
                r["spread"] = spread(r, args.work, args.spread)
                print(f"robot {r['robot']}: its own spread over {args.spread} more seeds",
                      flush=True)
        (args.work / "results.json").write_text(json.dumps(results, indent=1))
    for r in results:  # from each robot's report, so the tables follow identify.DETERMINED
        report = args.work / f"robot{r['robot']}" / "robot-physics.report.json"
        found = json.loads(report.read_text())
        r["identify"]["determined"] = determined(found)
        r["identify"]["fitted"] = len(found["parameters"])
    text = markdown(results)
    print(text)
    if not args.no_docs:
        write_doc(text)


if __name__ == "__main__":
    main()
