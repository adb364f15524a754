"""One text line (and its level) per event for ``log/events``."""

from __future__ import annotations

from shared.messages import (
    AgentMessage,
    EpisodeStarted,
    EpisodeStopped,
    ErrorEvent,
    EStopTriggered,
    ExecutionAborted,
    ExecutionFinished,
    ExecutionRejected,
    ExecutionStarted,
    Message,
    SkillCombined,
    SkillTrained,
    ToolCallMade,
)


def describe(msg: Message) -> tuple[str, str]:
    """The text and log level of an event (its type name, DEBUG, for one without its own text)."""
    if isinstance(msg, ExecutionStarted):
        return f"execution {msg.execution_id[:8]} started: {msg.skill or '-'}, {msg.duration:.1f} s", "INFO"
    if isinstance(msg, ExecutionFinished):
        return (
            f"execution {msg.execution_id[:8]} finished: rms {msg.rms_error_mm:.1f} mm, "
            f"max {msg.max_error_mm:.1f} mm"
        ), "INFO"
    if isinstance(msg, ExecutionAborted):
        return f"execution {msg.execution_id[:8]} aborted: {msg.reason}", "WARN"
    if isinstance(msg, ExecutionRejected):
        return f"execution {msg.execution_id[:8]} rejected: {'; '.join(msg.reasons)}", "WARN"
    if isinstance(msg, EStopTriggered):
        return f"E-STOP from {msg.source}: {msg.reason}", "ERROR"
    if isinstance(msg, ToolCallMade):
        state = "valid" if msg.valid else f"invalid ({msg.error})"
        return f"tool call {msg.call.name}({msg.call.arguments}) attempt {msg.attempt}: {state}", "INFO"
    if isinstance(msg, AgentMessage):
        return f"{msg.role}: {msg.text}", "INFO"
    if isinstance(msg, ErrorEvent):
        return f"{msg.source} {msg.kind} error on {msg.key}: {msg.error}", "ERROR"
    if isinstance(msg, EpisodeStarted):
        return f"episode {msg.episode_id[:8]} started ({msg.kind}, {msg.task or msg.skill or '-'})", "DEBUG"
    if isinstance(msg, EpisodeStopped):
        return f"episode {msg.episode_id[:8]} {msg.outcome} {msg.reason}".rstrip(), "DEBUG"
    if isinstance(msg, SkillTrained):
        return f"skill {msg.name} trained from {msg.n_demos} demonstrations", "INFO"
    if isinstance(msg, SkillCombined):
        return f"skill {msg.name} combined from {msg.sources}", "INFO"
    return msg.TYPE, "DEBUG"


#: The events drawn as a line of ``log/events`` (each has its own text above).
DESCRIBED_TYPES: tuple[type[Message], ...] = (
    ExecutionStarted,
    ExecutionFinished,
    ExecutionAborted,
    ExecutionRejected,
    EStopTriggered,
    ToolCallMade,
    AgentMessage,
    ErrorEvent,
    EpisodeStarted,
    EpisodeStopped,
    SkillTrained,
    SkillCombined,
)
