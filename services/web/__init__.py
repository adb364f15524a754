"""``skillweave web``: the stack in a browser (chat, scene, preview and confirm, e-stop, skills).

The process holds no state of its own: every page action is one of the bus verbs the command
line uses (``agent/say``, ``robot/estop``, ``robot/mode``, ``perception/capture``, the skill
engine's list/combine/check-compat, the recorder's episodes, every service's health), and a
WebSocket pushes the live events to the page as JSON.

Parts: :mod:`.encoding` (bus messages to JSON), :mod:`.auth` (the bind and token rules),
:mod:`.gateway` (the bus verbs, behind a small port a test can fake), :mod:`.verdict` (the
task's live success judged from the simulator's ground truth), :mod:`.app` (the Starlette
application), :mod:`.service` (the process: a Bus and uvicorn), :mod:`.cli` (the command).
"""
