"""The skill engine: TP-KMP skills learned from demonstrations, combined, stored on disk.

Math (no files, no bus; scikit-learn style): :mod:`.gmm`, :mod:`.gmr`, :mod:`.kernels`,
:mod:`.kmp`, :mod:`.tpkmp`, :mod:`.combine`. Data in: :mod:`.demos` (JSON),
:mod:`.recordings` (MCAP). The library and the API other services call: :mod:`.library`;
rebuilding it from the event log: :mod:`.rebuild`. The Zenoh node: :mod:`.service`; the
command line: :mod:`.cli`; schemas: :mod:`.schema`. See docs/skills.md.

Kept empty of imports so ``import services.skills.cli`` stays cheap.
"""
