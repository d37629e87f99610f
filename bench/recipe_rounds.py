"""Did a recipe fly the recorded rounds? Each stage of a `bench/recipes.py` folder, round by round, against the round
tables of the runs that made the shipped policies (bench/results/apf_student_*_epyc.json, mission_route_epyc.json,
route_10hz_epyc.json, route_ff_epyc.json): every field but the wall time, compared exactly. Prints JSON: per stage the
rounds compared and the first differences (none: the same run).
A folder run with `--seed-offset K` is another training seed: its rounds cannot be the recorded ones, so each stage's
flown success and crashes are set beside the recorded seed's, round by round and over the stage's last rounds.

    python bench/recipe_rounds.py runs/recipes
    python bench/recipe_rounds.py runs/recipes_s100
"""

from __future__ import annotations

import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import emit  # noqa: E402
from recipes import RECORD, STAGES  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def entry(table: dict, name: str) -> dict:
    """The entry of `table` whose key is `name`, or starts with `name` and a note in brackets."""
    return next(v for k, v in table.items() if k.split(" (")[0] == name)


def recorded_rounds() -> dict[str, list[dict]]:
    """Each stage's recorded round table, from the JSON of the runs it repeats."""
    sizes, fields, targets = (json.loads((RESULTS / f"apf_student_{n}_epyc.json").read_text())
                              for n in ("sizes", "fields", "evasive"))
    state, cams = targets["teacher_stages"], targets["cameras"]
    route = json.loads((RESULTS / "mission_route_epyc.json").read_text())["runs"]
    ten = json.loads((RESULTS / "route_10hz_epyc.json").read_text())["runs"]
    ff = json.loads((RESULTS / "route_ff_epyc.json").read_text())["runs"]
    return {"ring_sizes30": sizes["thirty_rounds"]["training"]["rounds"], "ring_sizes_cams": sizes["cameras"]["rounds"],
            "fields": fields["teacher_training"], "fields_cams": fields["cameras_training"],
            "fields3": fields["teacher_15_rounds"]["training"],
            "fields3_cams": fields["cameras_of_the_15_round_teacher"]["training"],
            **{name: entry(state, name)["rounds"] for name in ("evasive", "evasive2", "evasive3", "ev4_control",
                                                               "ev5_evasive", "ev6_evasive")},
            **{name: entry(cams, name)["rounds"] for name in ("cams8", "evasive_cams", "targets_cams")},
            "route_seed31": route["state_route_seed31"]["rounds"],
            **{name: route[f"camera_{name}"]["rounds"] for name in ("route_cams31", "route_cams31b")},
            "route_10hz31": ten["state_route_10hz31"]["rounds"], "route_10hz_cams31": ten["camera_route_10hz_cams31"]["rounds"],
            "route_ff31": ff["state_route_ff31"]["rounds"], "route_ff_cams31": ff["camera_route_ff_cams31"]["rounds"]}


def flown_rounds(out: Path, name: str) -> list[dict]:
    """A stage's rounds so far: a camera stage's distill.csv, a state stage's rows in its log."""
    table = out / name / "distill.csv"
    if table.is_file():
        with table.open() as f:
            return list(csv.DictReader(f))
    log = out / "logs" / f"{name}.log"
    lines = log.read_text().splitlines() if log.is_file() else []
    return [json.loads(line) for line in lines if line.startswith('{"round"')]


def same(a, b) -> bool:
    try:  # the camera tables were read back from CSV: numbers as text
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == str(b)


def compare(flown: list[dict], recorded: list[dict]) -> dict:
    pairs = list(zip(flown, recorded))
    differences = [{"round": mine["round"], "field": k, "recorded": theirs.get(k), "flown": v}
                   for mine, theirs in pairs for k, v in mine.items() if k != "wall_seconds" and not same(v, theirs.get(k))]
    return {"rounds_compared": len(pairs), "rounds_recorded": len(recorded),
            "values_compared": sum(len(mine) - ("wall_seconds" in mine) for mine, _ in pairs),
            "differences": differences[:10]}


LAST = 3  # the rounds a stage's outcome is read over: a round's success swings by several points


def beside(flown: list[dict], recorded: list[dict]) -> dict:
    """Another seed's rounds beside the recorded seed's: success and crashes per round, and over the last rounds."""
    def column(rows: list[dict], key: str) -> list[float]:
        return [round(float(r[key]), 4) for r in rows]

    def last(rows: list[dict], key: str) -> float:
        return round(sum(float(r[key]) for r in rows[-LAST:]) / LAST, 4)

    done = len(flown) >= len(recorded)  # every stage has more than LAST rounds
    return {"rounds_flown": len(flown), "rounds_recorded": len(recorded),
            **{f"{key}_{who}": column(rows, key) for key in ("success", "crashes")
               for who, rows in (("flown", flown), ("recorded", recorded))},
            **{f"last_{LAST}_{key}_{who}": last(rows, key) if done else None for key in ("success", "crashes")
               for who, rows in (("flown", flown), ("recorded", recorded))}}


@dataclass
class Args:
    out: tyro.conf.Positional[str]  # a bench/recipes.py folder


def main(args: Args) -> dict:
    out = Path(args.out)
    record = out / RECORD
    if not record.is_file():
        raise SystemExit(f"recipe_rounds.py: {out} holds no {RECORD}: not a bench/recipes.py folder")
    kind = json.loads(record.read_text())
    if kind["smoke"]:
        raise SystemExit(f"recipe_rounds.py: {out} was run with --smoke; its rounds are one short flight each, "
                         "with nothing recorded to compare them to")
    offset = kind.get("seed_offset", 0)
    recorded = recorded_rounds()
    flown = {s.name: flown_rounds(out, s.name) for s in STAGES}
    set_beside = beside if offset else compare
    stages = {name: set_beside(rows, recorded[name]) for name, rows in flown.items() if rows}
    return {"bench": "recipe_rounds", "out": str(out), "seed_offset": offset, "finished": list(kind["stages"]),
            "stages": stages,
            "shipped": {name: {k: v for k, v in e.items() if k in ("shipped", "max_abs_weight_difference")}
                        for name, e in kind["stages"].items() if "shipped" in e}}


if __name__ == "__main__":
    emit(main(tyro.cli(Args)))
