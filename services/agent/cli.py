"""``skillweave agent | chat | say | schema``: the conversation from the command line.

``say "..." --scene SCENE.json --library DIR`` runs with no bus at all and prints the chosen
tool calls and messages; without ``--scene`` it is a thin client of the running agent service
(its ``agent/say`` verb): the agent service holds the conversation (one per ``--session``, so a
second ``say`` sees the first one's turn), asks perception for the scene, the skill engine for
the prediction and the robot to execute, so the command line needs no motion rights and the
trajectory goes from the skill engine to the robot through the agent once. ``chat`` is the same
with a REPL. Imports of the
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


def _session_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--session",
        metavar="NAME",
        help="the agent service's conversation to talk in (default: 'default' for say, a new one "
        "for each chat); ignored with --scene",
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
    say.add_argument(
        "--confirm",
        action="store_true",
        help="ask before any motion (without --scene: the agent plans a dry run first, then you say yes)",
    )
    _session_arg(say)
    _motion_arg(say)
    _backend_args(say)
    say.set_defaults(func=cmd_say)

    chat = subparsers.add_parser("chat", help="talk to the robot (a REPL with history)")
    chat.add_argument("--scene", metavar="SCENE.json", help="use this scene instead of asking perception")
    _library_arg(chat)
    chat.add_argument("--dry-run", action="store_true", help="predict but do not move the robot")
    chat.add_argument("--confirm", action="store_true", help="ask before any motion")
    _session_arg(chat)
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
    from .rolefit import load_taught
    from .schema_gen import SchemaGenerator
    from .tools import ToolRegistry

    skills = load_library(conf.library)
    registry = ToolRegistry(skills.values(), taught=load_taught(conf.library, skills))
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
    # without a port (``--scene``) there is no skill engine to analyse a combination: the agent
    # reaches the skill engine only over the bus, so such a combination is a schema only
    return Agent(
        backend,
        registry,
        port=port,
        schema_generator=generator,
        confirm=confirm,
        events=events,
    )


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


#: How long ``say`` waits for the agent service's answer: planning (up to three model requests)
#: and, unless ``wait`` is off, the motion to its end; the agent service's own deadlines (the
#: model's timeout, the motion's watch) end a turn well before this.
SAY_TIMEOUT_S = 900.0


class AgentClient:
    """A thin client of the running agent service: one conversation (``session``) held there.

    Each :meth:`say` is one ``agent/say`` query; the reply comes back as the agent's
    :class:`~.agent.TurnResult`, so the command line prints exactly what the in-process agent
    prints. Ctrl-C during a motion asks the robot to stop (the agent service, not this process,
    is the motion's commander, so leaving would not stop it)."""

    def __init__(self, bus: Any, session: str, timeout: float = SAY_TIMEOUT_S) -> None:
        self.bus = bus
        self.session = session
        self.timeout = timeout
        self.history: list[tuple[str, Any]] = []

    def say(self, text: str, dry_run: bool = False) -> Any:
        from shared.bus import BusError, NoResponder, RemoteError
        from shared.messages import SayReply, SayRequest, StopRequest

        from .agent import TurnResult

        req = SayRequest(text=text, dry_run=dry_run, session=self.session)
        try:
            reply = self.bus.get(
                self.bus.keys.agent_say, req, SayReply, timeout=self.timeout, raise_on_error=False
            )
        except KeyboardInterrupt:
            try:
                self.bus.get(
                    self.bus.keys.robot_stop,
                    StopRequest(source=self.bus.service, reason="Ctrl-C at skillweave say"),
                    timeout=2.0,
                )
            except BusError:
                pass
            raise
        except NoResponder:
            raise AgentUnavailable(
                f"no agent service answers {self.bus.keys.agent_say} "
                "(start the stack with `skillweave up`, or `skillweave agent`; "
                "or give --scene to plan without the services)"
            ) from None
        except RemoteError as exc:  # an answer that is not a SayReply (e.g. a crashed handler)
            raise AgentUnavailable(f"the agent service failed: {exc}") from None
        except BusError as exc:
            raise AgentUnavailable(f"the agent service did not answer: {exc}") from None
        if not isinstance(reply, SayReply):  # an error reply of the base type
            result = TurnResult(messages=[reply.error or "the agent service failed"], outcome="failed")
        else:
            result = TurnResult(
                tool_calls=list(reply.tool_calls),
                messages=list(reply.messages),
                executed=list(reply.executed),
                outcome=reply.outcome,
                attempts=reply.attempts,
                rejected=list(reply.rejected),
            )
        self.history.append((text, result))
        return result

    def reset(self) -> None:
        """A new conversation: the agent service keeps the old one, this client stops using it."""
        import uuid

        self.session = f"chat-{uuid.uuid4().hex[:8]}"
        self.history.clear()


class AgentUnavailable(RuntimeError):
    """The agent service is not running or did not answer; the message says what to do."""


def _confirmed_say(client: AgentClient, text: str, dry_run: bool, confirm: Any) -> Any:
    """``--confirm`` through the agent service: plan a dry run, show it, and run it on a yes."""
    if confirm is None or dry_run:
        return client.say(text, dry_run=dry_run)
    plan = client.say(text, dry_run=True)
    skills = [e.get("skill") for e in plan.executed if e.get("predicted_points") is not None]
    if plan.failed or not skills:
        return plan  # nothing would move
    if not confirm(f"run {', '.join(str(s) for s in skills)}?"):
        plan.messages.append("Not moving: you declined.")
        return plan
    return client.say(text)


def cmd_say(args: argparse.Namespace) -> int:
    from shared.skill_schema import SchemaError

    from .openai_client import BackendError

    confirm = _ask if args.confirm else None
    try:
        if args.scene:
            scene = load_scene_file(args.scene)
            agent = build_agent(agent_config(args), confirm=confirm)
            result = agent.say(args.text, scene=scene, dry_run=args.dry_run)
        else:
            from shared.bus import Bus
            from shared.cliconfig import bus_config

            with Bus.from_config("cli", bus_config(args)) as bus:
                client = AgentClient(bus, getattr(args, "session", None) or "default")
                result = _confirmed_say(client, args.text, args.dry_run, confirm)
    except AgentUnavailable as exc:
        print(f"skillweave: {exc}", file=sys.stderr)
        return 1
    except (ValueError, SchemaError, BackendError) as exc:
        return _err(str(exc))
    _print_result(result, args.json)
    return 1 if result.failed else 0


def cmd_chat(args: argparse.Namespace) -> int:
    import uuid

    from shared.skill_schema import SchemaError

    confirm = _ask if args.confirm else None
    try:
        scene = load_scene_file(args.scene) if args.scene else None
        if scene is not None:
            agent = build_agent(agent_config(args), confirm=confirm)
            return _repl(agent, scene, args.dry_run)
        from shared.bus import Bus
        from shared.cliconfig import bus_config

        with Bus.from_config("cli", bus_config(args)) as bus:
            client = AgentClient(bus, getattr(args, "session", None) or f"chat-{uuid.uuid4().hex[:8]}")
            return _repl(client, None, args.dry_run, confirm)
    except AgentUnavailable as exc:
        print(f"skillweave: {exc}", file=sys.stderr)
        return 1
    except (ValueError, SchemaError) as exc:
        return _err(str(exc))


def _repl(agent: Any, scene: Any, dry_run: bool, confirm: Any = None) -> int:
    """The chat loop over an in-process :class:`~.agent.Agent` (``--scene``) or an
    :class:`AgentClient` of the agent service."""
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
            if isinstance(agent, AgentClient):
                agent.reset()
            else:
                agent.backend.reset()
                agent.history.clear()
            continue
        if isinstance(agent, AgentClient):
            result = _confirmed_say(agent, line, dry_run, confirm)
        else:
            result = agent.say(line, scene=scene, dry_run=dry_run)
        _print_result(result, as_json=False)


def cmd_agent(args: argparse.Namespace) -> int:
    from .service import run_service

    return run_service(agent_config(args))


def cmd_schema_generate(args: argparse.Namespace) -> int:
    from shared.cliconfig import config_from_args
    from shared.command_configs import SchemaGenerateConfig
    from shared.skill_schema import SchemaError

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
