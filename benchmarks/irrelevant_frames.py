"""Irrelevant frames (issue 13): what extra detected objects that play no role do to success.

Grasp-and-place (the cracker box onto the coffee can) taught by the simulated teacher and
evaluated on novel scenes by ``skillweave eval`` (in one process), three times with the same
demonstrations' scenes and the same eval scenes — the meat can and the bowl always stand on the
table — and only the task's frames different: 0, 1 (+ potted_meat_can) or 2 (+ bowl) extra
frames that play no role. Each variant is a copy of tasks/grasp_and_place.yaml in a folder of its
own. Prints one JSON line per variant and seed.

    PYTHONPATH=$PWD .venv/bin/python benchmarks/irrelevant_frames.py --episodes 20 --seeds 0 1
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
EXTRA = ("potted_meat_can", "bowl")


def variant(folder: Path, extra: int) -> Path:
    """grasp_and_place with ``extra`` of :data:`EXTRA` as frames, the rest as clutter."""
    data = yaml.safe_load((ROOT / "tasks" / "grasp_and_place.yaml").read_text())
    frames = ["cracker_box", "master_chef_can", *EXTRA[:extra]]
    data["objects"] = {"frames": frames, "world": list(EXTRA[extra:])}
    for name in EXTRA[:extra]:
        data["fields"][f"{name}_object"] = f"A detected object of the scene (the {name.replace('_', ' ')})."
    # the same scenes for every variant: the sampler lays out frames and clutter alike
    data["eval_layout"] = None
    out = folder / f"extra{extra}"
    out.mkdir()
    (out / "grasp_and_place.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return out


def frame_spread(library: Path) -> dict[str, list[float]]:
    """Per frame of the trained skill: the local KMP's position standard deviation (√ of the
    covariance's largest eigenvalue, mm) at its most certain moment and its median over the motion.
    A frame that matters is sure somewhere (where the hand acts on it); one that plays no role is
    not, anywhere — so TP-KMP's product of Gaussians gives it little weight."""
    import numpy as np

    from services.skills.library.store import SkillLibrary

    lib = SkillLibrary(library)
    skill = lib.load(str(lib.list()[0]["name"]))
    out = {}
    for fm in skill.model.frames_:
        sd = np.sqrt(np.linalg.eigvalsh(fm.kmp.ref_cov_[:, :3, :3])[:, -1]) * 1000
        out[fm.name] = [round(float(sd.min()), 1), round(float(np.median(sd)), 1)]
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--extras", type=int, nargs="+", default=[0, 1, 2])
    args = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            for extra in args.extras:
                base = Path(tmp) / f"s{seed}"
                base.mkdir(exist_ok=True)
                folder = variant(base, extra)
                library = base / f"skills{extra}"
                proc = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "shared.cli",
                        "-q",
                        "eval",
                        "--skill",
                        "grasp_and_place",
                        "--tasks",
                        str(folder),
                        "--episodes",
                        str(args.episodes),
                        "--seed",
                        str(seed),
                        "--no-perception",
                        "--json",
                        "--library",
                        str(library),
                    ],
                    cwd=ROOT,
                    env=env,
                    capture_output=True,
                    text=True,
                )
                line = next((x for x in proc.stdout.splitlines()[::-1] if x.startswith("{")), None)
                rep = json.loads(line) if line else {"error": proc.stderr[-800:]}
                print(
                    json.dumps(
                        {
                            "extra_frames": extra,
                            "seed": seed,
                            **{
                                k: rep.get(k)
                                for k in (
                                    "success_rate",
                                    "successes",
                                    "episodes",
                                    "failures",
                                    "error",
                                    "demos",
                                )
                            },
                            "frame_sd_mm": frame_spread(library) if library.is_dir() else {},
                        }
                    ),
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
