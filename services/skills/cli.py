"""``skillweave skills ...``: train, predict, list, show, delete, combine, check-compat, serve.

Every command works on the library directory without the bus (``--library DIR``, else
``$SKILLWEAVE_SKILLS``, else ``./skills``); ``serve`` runs the skills service on Zenoh.
Module-level imports stay cheap: numpy and the engine load inside the handlers.

A library folder that does not exist is an error (exit 1, one line on stderr) for every
command that reads one — a mistyped ``--library`` must not read as "no skills". ``train``
and ``rebuild`` write a library and create it; ``serve`` creates its default folder (so
``skillweave up`` starts in a fresh folder) but refuses a ``--library`` that is not there.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def _parse_source(text: str) -> tuple[str, str]:
    if ":" not in text:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SkillName:self.field")
    skill, fld = text.split(":", 1)
    if not skill or not fld:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SkillName:self.field")
    return skill, fld if fld.startswith("self.") else f"self.{fld}"


def register(subparsers: Any) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--library",
        metavar="DIR",
        default=None,
        help="skill library directory (default: $SKILLWEAVE_SKILLS or ./skills)",
    )

    sk = subparsers.add_parser(
        "skills",
        help="train, predict, combine and manage TP-KMP skills",
        description="Train, predict, combine and manage TP-KMP skills in the skill library.",
    )
    sub = sk.add_subparsers(dest="skills_command", metavar="SUBCOMMAND")
    sk.set_defaults(func=lambda args: (sk.print_help(), 2)[1])

    tr = sub.add_parser("train", parents=[common], help="train a skill from demonstrations")
    src = tr.add_mutually_exclusive_group(required=True)
    src.add_argument("--demos", metavar="DEMOS.json", help="demonstrations as JSON (see docs/skills.md)")
    src.add_argument(
        "--from",
        dest="recordings",
        metavar="REC.mcap",
        nargs="+",
        help="one or more MCAP demonstration recordings (each holds a DemonstrationRecorded event)",
    )
    tr.add_argument("--task", default=None, help="with --from: only demonstrations of this task")
    tr.add_argument("--name", required=True, help="skill name, Skill + CamelCase (e.g. SkillGraspAndPlace)")
    tr.add_argument(
        "--schema", metavar="FILE", help="schema YAML (thesis appendix B format); default: generated"
    )
    tr.add_argument("--components", type=int, default=26, help="GMM components per frame (26)")
    tr.add_argument("--lam", type=float, default=0.1, help="KMP mean regularisation λ (0.1)")
    tr.add_argument("--lam-c", type=float, default=None, help="KMP covariance regularisation λ_c (default λ)")
    tr.add_argument("--length-scale", type=float, default=0.1, help="kernel length scale (0.1)")
    tr.add_argument("--kernel", choices=("matern52", "squared_exponential"), default="matern52")
    tr.add_argument("--points", type=int, default=150, help="reference points N (150)")
    tr.add_argument(
        "--shrinkage", type=float, default=0.5, help="reference covariance shrinkage β (0.5; 0 = thesis)"
    )
    tr.add_argument("--seed", type=int, default=0, help="GMM seed (0)")
    tr.add_argument("--overwrite", action="store_true", help="replace an existing skill of that name")
    tr.add_argument("--json", action="store_true", help="print the result as JSON")
    tr.set_defaults(func=_train)

    pr = sub.add_parser("predict", parents=[common], help="predict a skill's trajectory for frame poses")
    pr.add_argument("name")
    pr.add_argument(
        "--frames", metavar="FRAMES.json", required=True, help='{"frames": [{"name", "pose"}...]}'
    )
    pr.add_argument("--points", type=int, default=None, help="number of points (default: the skill's N)")
    pr.add_argument(
        "--duration", type=float, default=None, help="seconds (default: the demonstrations' mean)"
    )
    pr.add_argument(
        "--json", action="store_true", help="print t, position, quaternion, gripper, mean, cov as JSON"
    )
    pr.add_argument("--no-cov", action="store_true", help="leave the covariance out of the JSON")
    pr.set_defaults(func=_predict)

    ls = sub.add_parser("list", parents=[common], help="list the skills in the library")
    ls.add_argument("--json", action="store_true")
    ls.set_defaults(func=_list)

    sh = sub.add_parser("show", parents=[common], help="show a skill's schema and provenance")
    sh.add_argument("name")
    sh.add_argument("--json", action="store_true")
    sh.set_defaults(func=_show)

    de = sub.add_parser("delete", parents=[common], help="delete a skill")
    de.add_argument("name")
    de.set_defaults(func=_delete)

    co = sub.add_parser(
        "combine", parents=[common], help="combine frames of existing skills into a new skill"
    )
    co.add_argument(
        "--from",
        dest="sources",
        metavar="SKILL:self.field",
        action="append",
        type=_parse_source,
        required=True,
        help="a frame to take, in order (repeat)",
    )
    co.add_argument("--name", default=None, help="name of the new skill (default: derived from the sources)")
    co.add_argument(
        "--manipulate",
        choices=("auto", "on", "off"),
        default="auto",
        help="covariance manipulation: auto (from the compatibility analysis), on, off",
    )
    co.add_argument("--schema", metavar="FILE", help="schema YAML for the new skill (default: merged)")
    co.add_argument("--rho-max", type=float, default=30.0, help="manipulation scale ρ_max (30)")
    co.add_argument(
        "--no-gripper-arbitration",
        action="store_true",
        help="fuse the gripper like the pose instead of giving it to the frame that owns the pose",
    )
    co.add_argument("--overwrite", action="store_true")
    co.add_argument("--json", action="store_true")
    co.set_defaults(func=_combine)

    cc = sub.add_parser("check-compat", parents=[common], help="can these frames be combined, and how?")
    cc.add_argument("sources", metavar="SKILL:self.field", nargs="+", type=_parse_source)
    cc.add_argument("--json", action="store_true")
    cc.set_defaults(func=_check_compat)

    sy = sub.add_parser(
        "synth",
        help="write scripted demonstrations (DEMOS.json) and a novel scene (FRAMES.json)",
        description="Scripted demonstrations with known frame-relative key poses, for trying "
        "the engine without a robot (services/skills/synthetic.py).",
    )
    sy.add_argument(
        "skill",
        metavar="TASK",
        help="a task of the task folder whose file names a synthetic generator (synthetic: in "
        "tasks/*.yaml), or a generator: place, pour, insert",
    )
    sy.add_argument("--demos", type=int, default=4, help="number of demonstrations (4)")
    sy.add_argument("--seed", type=int, default=0)
    sy.add_argument("--out", default="demos.json", help="DEMOS.json to write")
    sy.add_argument("--frames-out", default=None, help="also write FRAMES.json for a new random scene")
    sy.set_defaults(func=_synth)

    from .rebuild_cli import REBUILD_DESCRIPTION, add_rebuild_arguments, cmd_rebuild

    rb = sub.add_parser(
        "rebuild",
        parents=[common],
        help="alias of `skillweave retrain`: rebuild the library from the event log (MCAP)",
        description=REBUILD_DESCRIPTION,
    )
    add_rebuild_arguments(rb, library=False)
    rb.set_defaults(func=cmd_rebuild)

    sv = sub.add_parser("serve", parents=[common], help="run the skills service on the bus")
    sv.add_argument(
        "--recordings",
        metavar="DIR",
        default=None,
        help="where train requests naming episode ids look (default: $SKILLWEAVE_RECORDINGS or ./recordings)",
    )
    sv.set_defaults(func=_serve)


def _fail(exc: Exception) -> int:
    print(f"error: {exc}", file=sys.stderr)
    return 1


def _existing_library(args: argparse.Namespace, name: str | None = None) -> Any:
    """The :class:`SkillLibrary` of ``--library`` (or its default), which must exist.

    Raises :class:`shared.cli.CommandError` (exit 1, ``error: ...`` on stderr) naming the
    folder; with ``name`` the message starts as a missing skill's does ("no skill named ...")."""
    from shared.cli import CommandError

    from .library import SkillLibrary

    lib = SkillLibrary(args.library)
    if not lib.path.is_dir():
        why = "does not exist" if not lib.path.exists() else "is not a folder"
        head = f"no skill named {name!r}: " if name else ""
        raise CommandError(f"{head}skill library {lib.path} {why}")
    return lib


def _train(args: argparse.Namespace) -> int:
    import time

    from shared.cli import Progress
    from shared.skill_schema import SchemaError, load_schema

    from .demos import load_demos_json
    from .errors import SkillError
    from .library import SkillLibrary, train_skill

    # two steps a person waits for: reading the demonstrations, fitting the model (the bar's
    # clock runs while the frames are fitted); nothing on stdout changes
    with Progress(2, f"{args.name}: reading demonstrations", to="stderr") as bar:
        try:
            if args.demos:
                demos = load_demos_json(args.demos)
                provenance: dict[str, Any] = {"source": {"demos_json": str(args.demos)}}
            else:
                from .recordings import load_demos_mcap

                demos = load_demos_mcap(
                    args.recordings, task=args.task, warn=lambda m: bar.line(f"warning: {m}")
                )
                provenance = {"source": {"recordings": [str(p) for p in args.recordings]}}
            for i, d in enumerate(demos):
                if d.repeated_samples:
                    which = f"demonstration {i}" + (f" ({d.episode_id})" if d.episode_id else "")
                    bar.line(
                        f"note: {which}: {d.repeated_samples} sample(s) repeated the previous "
                        "timestamp and were merged (the first sample of each time kept)"
                    )
            bar.advance()
            bar.describe(f"{args.name}: fitting {len(demos)} demonstration(s)")
            schema = load_schema(args.schema) if args.schema else None
            t0 = time.perf_counter()
            skill = train_skill(
                SkillLibrary(args.library),
                args.name,
                demos,
                schema=schema,
                overwrite=args.overwrite,
                provenance=provenance,
                n_components=args.components,
                lam=args.lam,
                lam_c=args.lam_c,
                length_scale=args.length_scale,
                kernel=args.kernel,
                n_points=args.points,
                cov_shrinkage=args.shrinkage,
                seed=args.seed,
            )
            dt = time.perf_counter() - t0
            bar.advance()
        except (SkillError, SchemaError) as exc:
            bar.close()
            return _fail(exc)
    lib = SkillLibrary(args.library)
    out = {
        "ok": True,
        "name": skill.name,
        "path": str(lib.path / skill.name),
        "n_demos": len(demos),
        "n_frames": skill.n_frames,
        "fields": skill.schema.object_order,
        "train_s": round(dt, 4),
        "repeated_samples_merged": sum(d.repeated_samples for d in demos),
    }
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"trained {skill.name} from {len(demos)} demonstration(s), {skill.n_frames} frame(s) "
            f"({', '.join(skill.schema.object_order)}) in {dt:.2f} s -> {out['path']}"
        )
    return 0


def _predict(args: argparse.Namespace) -> int:
    from shared.skill_schema import SchemaError

    from .demos import load_frames_json
    from .errors import SkillError

    try:
        lib = _existing_library(args, args.name)
        names, poses = load_frames_json(args.frames)
        skill = lib.load(args.name)
        pred = skill.predict(poses, n_points=args.points, duration=args.duration)
    except (SkillError, SchemaError) as exc:
        return _fail(exc)
    if args.json:
        print(json.dumps(pred.to_json_dict(include_cov=not args.no_cov)))
    else:
        p0, p1 = pred.position[0], pred.position[-1]
        print(
            f"{skill.name}: {len(pred.t)} points over {pred.t[-1]:.2f} s with frames "
            f"{', '.join(f'{f}={n}' for f, n in zip(skill.schema.object_order, names, strict=False))}"
        )
        print(
            f"  start [{p0[0]:.3f}, {p0[1]:.3f}, {p0[2]:.3f}]  "
            f"end [{p1[0]:.3f}, {p1[1]:.3f}, {p1[2]:.3f}] m; "
            f"gripper {pred.gripper.min():.2f}..{pred.gripper.max():.2f}"
        )
    return 0


def _list(args: argparse.Namespace) -> int:
    lib = _existing_library(args)
    items = lib.list()
    if args.json:
        print(json.dumps({"library": str(lib.path), "skills": items}))
        return 0
    if not items:
        print(f"no skills in {lib.path}")
    for it in items:
        if "error" in it:
            print(f"{it['name']}: BROKEN ({it['error']})")
            continue
        comb = f"  (combined from {', '.join(it['combined_from'])})" if it["combined_from"] else ""
        print(f"{it['name']}  [{', '.join(it['schema']['object_order'])}]{comb}")
    return 0


def _show(args: argparse.Namespace) -> int:
    import yaml

    from shared.skill_schema import SchemaError

    from .errors import SkillError

    try:
        skill = _existing_library(args, args.name).load(args.name)
    except (SkillError, SchemaError) as exc:
        return _fail(exc)
    info = {k: v for k, v in skill.info.items() if k != "compatibility"}
    if args.json:
        print(json.dumps({"schema": skill.schema.to_dict(), "info": skill.info}))
    else:
        print(skill.schema.to_yaml().rstrip())
        print("---")
        print(yaml.safe_dump(info, sort_keys=False, width=100).rstrip())
    return 0


def _delete(args: argparse.Namespace) -> int:
    from .errors import SkillError

    try:
        _existing_library(args, args.name).delete(args.name)
    except SkillError as exc:
        return _fail(exc)
    print(f"deleted {args.name}")
    return 0


def _print_report(report: dict[str, Any]) -> None:
    print(f"verdict: {report['verdict']}")
    for r in report["reasons"]:
        print(f"  - {r}")
    for f in report["frames"]:
        own = ", ".join(f"{a:.2f}-{b:.2f}" for a, b in f["owned_intervals"]) or "nowhere"
        print(
            f"  {f['label']}: critical motion at s≈{f['critical_s']:.2f} (region {f['region'] + 1}); "
            f"dominates {own}"
        )
    for p in report["pairs"]:
        print(f"  {p['first']} + {p['second']}: {p['status']} ({p['reason']})")


def _combine(args: argparse.Namespace) -> int:
    from shared.skill_schema import SchemaError, load_schema

    from .errors import CompatibilityError, SkillError
    from .library import combine_skills

    try:
        lib = _existing_library(args)
        schema = load_schema(args.schema) if args.schema else None
        skill, report = combine_skills(
            lib,
            args.sources,
            name=args.name,
            manipulate=args.manipulate,
            schema=schema,
            overwrite=args.overwrite,
            rho_max=args.rho_max,
            gripper_follows_pose=not args.no_gripper_arbitration,
        )
    except CompatibilityError as exc:
        if args.json:
            print(json.dumps({"ok": False, "error": str(exc), "report": exc.report}))
        else:
            _print_report(exc.report)
        return _fail(exc)
    except (SkillError, SchemaError) as exc:
        return _fail(exc)
    applied = skill.info["manipulation"]["applied"]
    if args.json:
        print(
            json.dumps(
                {
                    "ok": True,
                    "name": skill.name,
                    "manipulated": applied,
                    "report": report.to_dict(),
                    "schema": skill.schema.to_dict(),
                }
            )
        )
    else:
        print(
            f"combined {skill.name} from {', '.join(f'{s}:{f}' for s, f in args.sources)} "
            f"({'with' if applied else 'without'} covariance manipulation)"
        )
        _print_report(report.to_dict())
    return 0


def _check_compat(args: argparse.Namespace) -> int:
    from shared.skill_schema import SchemaError

    from .errors import SkillError
    from .library import check_compatibility

    try:
        report = check_compatibility(_existing_library(args), args.sources)
    except (SkillError, SchemaError) as exc:
        return _fail(exc)
    if args.json:
        print(json.dumps(report.to_dict()))
    else:
        _print_report(report.to_dict())
    return 0


def _synth(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from shared.geometry import matrix_to_pose

    from .demos import demos_to_data
    from .synthetic import generator_for, make_skill_demos

    try:
        generator_for(args.skill)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    demos, _ = make_skill_demos(args.skill, args.demos, seed=args.seed)
    Path(args.out).write_text(json.dumps(demos_to_data(demos)))
    print(f"wrote {len(demos)} {args.skill} demonstration(s) to {args.out}")
    if args.frames_out:
        _, scenes = make_skill_demos(args.skill, 1, seed=args.seed + 1000)
        frames = [
            {"name": n, "pose": np.round(matrix_to_pose(F), 6).tolist()}
            for n, F in zip(demos[0].frame_names, scenes[0], strict=True)
        ]
        Path(args.frames_out).write_text(json.dumps({"frames": frames}, indent=1))
        print(f"wrote a new scene with {len(frames)} frame(s) to {args.frames_out}")
    return 0


def _serve(args: argparse.Namespace) -> int:
    from .library import SkillLibrary
    from .service import main as service_main

    if args.library is not None:
        _existing_library(args)  # a --library that is not there is a typo, not a new library
    else:
        default = SkillLibrary(None).path
        if not default.exists():
            default.mkdir(parents=True)
            print(f"skills: created the empty skill library {default}", file=sys.stderr, flush=True)

    from shared.cliconfig import config_from_args
    from shared.config import SkillsConfig

    return int(service_main(config_from_args(SkillsConfig, args)) or 0)
