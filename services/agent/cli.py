"""``skillweave agent | chat | say | schema``: the conversation from the command line.

``say "..." --scene SCENE.json --library DIR`` runs with no bus at all and prints the chosen
tool calls and messages; without ``--scene`` it asks the running services (perception for
the scene, the skill engine for the prediction, the robot to execute). Imports of the
planner, the model and the bus happen inside the handlers so ``skillweave --help`` stays fast.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from shared.config import AgentConfig


def _backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--backend",
        choices=("offline", "openai"),
        default="offline",
        help="offline: the embedded planner (default, no server); openai: an OpenAI-compatible server",
    )
    p.add_argument(
        "--base-url",
        help="chat-completions base URL, e.g. http://127.0.0.1:8000/v1 (env SKILLWEAVE_LLM_BASE_URL)",
    )
    p.add_argument("--model", help="model name on that server (env SKILLWEAVE_LLM_MODEL)")
    p.add_argument(
        "--api-key-env",
        default="SKILLWEAVE_LLM_API_KEY",
        help="name of the environment variable holding the API key (never pass keys as arguments)",
    )
    p.add_argument("--timeout", type=float, default=60.0, help="seconds per model request (default 60)")


def _library_arg(p: argparse.ArgumentParser) -> None:
    """``--library DIR`` as in every ``skills`` command; ``--skills``, its old name here, still
    works (hidden, with a deprecation warning)."""
    from shared.cliconfig import add_deprecated_alias

    p.add_argument(
        "--library", metavar="DIR", help="skill library folder (env SKILLWEAVE_SKILLS, default ./skills)"
    )
    add_deprecated_alias(p, "--skills", "--library", metavar="DIR")


def _motion_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--motion-margin",
        type=float,
        default=30.0,
        metavar="S",
        help="seconds beyond a motion's duration (and beyond its last progress) to wait for the robot "
        "to report its end before calling it failed and stopping the robot (default 30)",
    )


def register(subparsers: Any) -> None:
    say = subparsers.add_parser("say", help="tell the robot what to do, once")
    say.add_argument("text", help="the request in plain language")
    say.add_argument("--json", action="store_true", help="print the result as JSON")
    say.add_argument(
        "--scene",
        metavar="SCENE.json",
        help="detected objects (a Scene message's 'objects', or the Scene itself); runs without the bus",
    )
    _library_arg(say)
    say.add_argument("--dry-run", action="store_true", help="predict but do not move the robot")
    say.add_argument("--confirm", action="store_true", help="ask before any motion")
    _motion_arg(say)
    _backend_args(say)
    say.set_defaults(func=cmd_say)

    chat = subparsers.add_parser("chat", help="talk to the robot (a REPL with history)")
    chat.add_argument("--scene", metavar="SCENE.json", help="use this scene instead of asking perception")
    _library_arg(chat)
    chat.add_argument("--dry-run", action="store_true", help="predict but do not move the robot")
    chat.add_argument("--confirm", action="store_true", help="ask before any motion")
    _motion_arg(chat)
    _backend_args(chat)
    chat.set_defaults(func=cmd_chat)

    agent = subparsers.add_parser("agent", help="run the agent service (queryable 'say' on the bus)")
    _library_arg(agent)
    _motion_arg(agent)
    _backend_args(agent)
    agent.set_defaults(func=cmd_agent)

    schema = subparsers.add_parser("schema", help="skill schemas: generate one for a new or combined skill")
    ssub = schema.add_subparsers(dest="schema_command", metavar="SUBCOMMAND")
    gen = ssub.add_parser("generate", help="write a validated schema (up to three attempts with a model)")
    gen.add_argument("--name", help="new skill's name, e.g. SkillInsertPeg or 'insert peg'")
    gen.add_argument("--description", help="what the new skill does (offline)")
    gen.add_argument(
        "--field",
        action="append",
        default=[],
        metavar="NAME:DESCRIPTION",
        help="an object field of the new skill, in object order (repeat)",
    )
    gen.add_argument(
        "--images", nargs="+", metavar="IMAGE", help="demonstration images (needs --backend openai)"
    )
    gen.add_argument(
        "--combine",
        nargs="+",
        metavar="SKILL:self.FIELD",
        help="sources of a combined skill in frame order, e.g. SkillGraspAndPlace:self.object_to_grasp",
    )
    gen.add_argument("--out", metavar="FILE", help="write the YAML here (default: print it)")
    _library_arg(gen)
    _backend_args(gen)
    gen.set_defaults(func=cmd_schema_generate)
    schema.set_defaults(func=lambda a: (schema.print_help(), 2)[1])


# -- helpers -------------------------------------------------------------------------------------


def _err(msg: str) -> int:
    print(f"skillweave: {msg}", file=sys.stderr)
    return 2


def load_scene_file(path: str) -> list[Any]:
    """Scene objects from a JSON file: a list of objects, ``{"objects": [...]}`` or a Scene message."""
    from pydantic import TypeAdapter, ValidationError

    from shared.messages import SceneObject

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"cannot read scene file {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"scene file {path} is not valid JSON: {exc.msg} (line {exc.lineno})") from None
    if isinstance(data, dict):
        data = data.get(
            "objects", data.get("scene", {}).get("objects") if isinstance(data.get("scene"), dict) else None
        )
    if not isinstance(data, list):
        raise ValueError(f"scene file {path} must hold a list of objects or an object with 'objects'")
    try:
        objs = TypeAdapter(list[SceneObject]).validate_python(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(x) for x in first["loc"])
        raise ValueError(f"scene file {path}: objects.{loc}: {first['msg']}") from None
    names = [o.name for o in objs]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise ValueError(
            f"scene file {path}: object names must be unique, repeated: {', '.join(sorted(dup))}"
        )
    return objs


def agent_config(args: argparse.Namespace) -> AgentConfig:
    """The :class:`shared.config.AgentConfig` of ``agent``/``say``/``chat``'s flags."""
    from shared.cliconfig import config_from_args
    from shared.config import AgentConfig

    return config_from_args(AgentConfig, args)


def build_agent(conf: AgentConfig, port: Any = None, confirm: Any = None, events: Any = None) -> Any:
    from .agent import Agent
    from .backends import OfflineBackend, OpenAIBackend
    from .library import load_library
    from .openai_client import ChatClient, ClientConfig
    from .schema_gen import SchemaGenerator
    from .tools import ToolRegistry

    skills = load_library(conf.library)
    registry = ToolRegistry(skills.values())
    generator: SchemaGenerator
    if conf.backend == "openai":
        config = ClientConfig.from_env(
            base_url=conf.base_url,
            model=conf.model,
            api_key=conf.api_key(),
            timeout_s=conf.timeout,
        )
        backend: Any = OpenAIBackend(config)
        generator = SchemaGenerator(ChatClient(config))  # its own connection and history
    else:
        backend = OfflineBackend()
        generator = SchemaGenerator()
    compat = None if port is not None else local_compat(conf.library)
    return Agent(
        backend,
        registry,
        port=port,
        compat=compat,
        schema_generator=generator,
        confirm=confirm,
        events=events,
    )


def local_compat(directory: Path) -> Any:
    """The skill engine's compatibility analysis run on the library folder itself (no bus).

    Skills that have only a schema (no trained model) cannot be analysed; the report says so
    and does not block the combination, which without a skill engine is a schema only.
    """

    def check(sources: list[tuple[str, str]]) -> dict[str, Any]:
        try:
            from services.skills.errors import SkillError
            from services.skills.library import check_compatibility
        except ImportError as exc:
            return {"verdict": "unknown", "compatible": True, "reasons": [f"skill engine unavailable: {exc}"]}
        try:
            return check_compatibility(directory, sources).to_dict()
        except (SkillError, OSError, KeyError) as exc:
            return {"verdict": "unknown", "compatible": True, "reasons": [f"not analysed: {exc}"]}

    return check


def _ask(question: str) -> bool:
    try:
        answer = input(f"{question} [y/N] ")
    except EOFError:
        return False
    return answer.strip().lower() in ("y", "yes")


def _print_result(result: Any, as_json: bool) -> None:
    if as_json:
        out = result.to_json()
        print(json.dumps(out, ensure_ascii=False))
        return
    for call in result.tool_calls:
        print(f"→ {call.name}({', '.join(f'{k}={v!r}' for k, v in call.arguments.items())})")
    for msg in result.messages:
        print(f"robot: {msg}")


# -- handlers ------------------------------------------------------------------------------------


def cmd_say(args: argparse.Namespace) -> int:
    from services.skills.schema import SchemaError

    from .openai_client import BackendError

    confirm = _ask if args.confirm else None
    try:
        if args.scene:
            scene = load_scene_file(args.scene)
            agent = build_agent(agent_config(args), confirm=confirm)
            result = agent.say(args.text, scene=scene, dry_run=args.dry_run)
        else:
            from .service import bus_agent

            with bus_agent(args, confirm=confirm) as agent:
                result = agent.say(args.text, dry_run=args.dry_run)
    except (ValueError, SchemaError, BackendError) as exc:
        return _err(str(exc))
    _print_result(result, args.json)
    return 1 if result.failed else 0


def cmd_chat(args: argparse.Namespace) -> int:
    from services.skills.schema import SchemaError

    confirm = _ask if args.confirm else None
    try:
        scene = load_scene_file(args.scene) if args.scene else None
        if scene is not None:
            agent = build_agent(agent_config(args), confirm=confirm)
            return _repl(agent, scene, args.dry_run)
        from .service import bus_agent

        with bus_agent(args, confirm=confirm) as agent:
            return _repl(agent, None, args.dry_run)
    except (ValueError, SchemaError) as exc:
        return _err(str(exc))


def _repl(agent: Any, scene: Any, dry_run: bool) -> int:
    print("Talk to the robot (empty line or Ctrl-D to leave, /history, /reset).")
    while True:
        try:
            line = input("you: ").strip()
        except EOFError:
            print()
            return 0
        if not line:
            return 0
        if line == "/history":
            for text, res in agent.history:
                said = " | ".join(res.messages) or ", ".join(c.name for c in res.tool_calls)
                print(f"  you: {text}\n  robot: {said}")
            continue
        if line == "/reset":
            agent.backend.reset()
            agent.history.clear()
            continue
        _print_result(agent.say(line, scene=scene, dry_run=dry_run), as_json=False)


def cmd_agent(args: argparse.Namespace) -> int:
    from .service import run_service

    return run_service(args)


def cmd_schema_generate(args: argparse.Namespace) -> int:
    from services.skills.schema import SchemaError
    from shared.cliconfig import config_from_args
    from shared.command_configs import SchemaGenerateConfig

    from .library import load_library
    from .openai_client import ChatClient, ClientConfig
    from .schema_gen import SchemaGenerationError, SchemaGenerator, schema_from_description

    conf = config_from_args(SchemaGenerateConfig, args)
    client = None
    if conf.backend == "openai":
        client = ChatClient(
            ClientConfig.from_env(
                base_url=conf.base_url,
                model=conf.model,
                api_key=conf.api_key(),
                timeout_s=conf.timeout,
            )
        )
    gen = SchemaGenerator(client)
    try:
        if args.combine:
            library = load_library(conf.library)
            sources = []
            for item in args.combine:
                skill, sep, fld = item.partition(":")
                if not sep or skill not in library:
                    raise SchemaError(
                        f"--combine {item!r}: expected SKILL:self.FIELD with a skill of the library "
                        f"({', '.join(library) or 'empty'})"
                    )
                library[skill].field(fld)  # raises naming the fields
                sources.append((library[skill], fld))
            result = gen.combine(sources, taken=list(library))
            schema, attempts = result.schema, result.attempts
        elif args.images:
            images = [Path(p).read_bytes() for p in args.images]
            mime = "image/jpeg" if args.images[0].lower().endswith((".jpg", ".jpeg")) else "image/png"
            result = gen.from_images(images, hint=args.description or "", mime=mime)
            schema, attempts = result.schema, result.attempts
        else:
            if not args.name or not args.description:
                raise SchemaError("give --name and --description (and --field), or --images, or --combine")
            fields = []
            for f in args.field:
                fname, sep, desc = f.partition(":")
                if not sep or not desc.strip():
                    raise SchemaError(f"--field {f!r}: expected NAME:DESCRIPTION")
                fields.append((fname.strip(), desc.strip()))
            schema, attempts = schema_from_description(args.name, args.description, fields), 1
    except (SchemaError, SchemaGenerationError, OSError) as exc:
        return _err(str(exc))
    text = schema.to_yaml()
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text, encoding="utf-8")
        print(f"wrote {args.out} ({schema.action_name}, {attempts} attempt(s))", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0
