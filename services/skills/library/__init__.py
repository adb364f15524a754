"""The skill library on disk and the calls other services make on it.

Layout (one directory per skill, the directory name is the schema's ``action_name``)::

    skills/<SkillName>/schema.yaml   what the agent reads (thesis appendix B format, validated)
    skills/<SkillName>/model.npz     the TP-KMP: numbers only (np.savez, loaded allow_pickle=False)
    skills/<SkillName>/skill.yaml    provenance: demonstrations, hyper-parameters, combined_from,
                                     compatibility report, created, sha256 of model.npz

The library directory is ``--library DIR``, else ``$SKILLWEAVE_SKILLS``, else ``./skills``.
A skill is written into a temporary directory and renamed into place, so a reader never
sees half a skill. The API functions (:mod:`.api`: :func:`train_skill`, :func:`predict_skill`,
:func:`combine_skills`, :func:`check_compatibility`) are the API the agent, the skills
service and the end-to-end demo use; they raise :class:`~services.skills.errors.SkillError`
subclasses whose messages can be shown to a person as they are.

Parts: :mod:`.store` (the directory), :mod:`.skill` (a loaded skill), :mod:`.modelfile`
(model.npz), :mod:`.validation` (skill.yaml checks), :mod:`.schemas` (schemas the engine
makes), :mod:`.api`. Import from ``services.skills.library``.
"""

from __future__ import annotations

from .api import check_compatibility, combine_skills, predict_skill, prediction_frames_from_poses, train_skill
from .modelfile import MODEL_FORMAT, TPKMP_PARAM_TYPES, model_from_arrays, model_to_arrays
from .schemas import combined_name, combined_schema, default_schema
from .skill import Skill
from .store import ENV_LIBRARY, SkillLibrary, default_library_path

__all__ = [
    "ENV_LIBRARY",
    "MODEL_FORMAT",
    "TPKMP_PARAM_TYPES",
    "Skill",
    "SkillLibrary",
    "check_compatibility",
    "combine_skills",
    "combined_name",
    "combined_schema",
    "default_library_path",
    "default_schema",
    "model_from_arrays",
    "model_to_arrays",
    "predict_skill",
    "prediction_frames_from_poses",
    "train_skill",
]
