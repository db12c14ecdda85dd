"""The run config: one pydantic model, plain data, TOML/JSON-serialisable, and where it comes
from. Sources, later ones winning: preset defaults (per environment) -> ``--config FILE``
(TOML, YAML or JSON) -> ``--set dotted.key=value`` -> explicit flags.

One module per concept; the names other modules and plugins use are imported from here
(``from etgl_cli.config import ConfigModel``):

- ``schema``: the models (``RunConfig``, ``ScheduleConfig``, ``ConfigModel`` for strategies'
  ``Config``), the limits, whether a schedule fits its frames;
- ``explain``: a pydantic error in one paragraph;
- ``files``: reading a TOML, YAML or JSON file of settings;
- ``values``: ``--set`` items, dotted keys (``flatten``) and a value as TOML (``toml_value``);
- ``value_sets``: the value sets a preset declares (``preset_values``);
- ``resolve``: the config from its sources, and settings that do not apply refused;
- ``flags``: ``etgl train``'s flags as a config;
- ``identity``: when two configs are the same trial, and what sets two configs apart.
"""

from etgl_cli.config.files import DuplicateKey, load_config_file
from etgl_cli.config.flags import build_config, parse_track
from etgl_cli.config.identity import (
    CHANGEABLE_ON_RESUME,
    changes_since_saved,
    differences,
    differences_text,
    population_key,
    same_trial,
    trial_differences,
    trial_identity,
)
from etgl_cli.config.resolve import merge, refuse_inapplicable, resolve, validate_config
from etgl_cli.config.schema import (
    LAYER_SIZES_TEXT,
    MAX_BATCH_SIZE,
    MAX_EVAL_EPISODES,
    MAX_HIDDEN_LAYERS,
    MAX_HIDDEN_WEIGHTS,
    MAX_LAYER_WIDTH,
    MAX_PHASE_TRANSITIONS,
    MAX_TORCH_THREADS,
    MAX_UPDATES_PER_EPISODE,
    SECTIONS,
    ConfigModel,
    CoverageConfig,
    LayerSizes,
    RunConfig,
    ScheduleConfig,
    applies_when,
    dump_for_file,
    refuse_misfit_schedule,
    schedule_misfits,
    validate_section,
)
from etgl_cli.config.value_sets import preset_value_sets, value_set_notes
from etgl_cli.config.values import (
    echoed_value,
    flatten,
    parse_set,
    parse_value,
    set_dotted,
    toml_value,
)

__all__ = [
    "CHANGEABLE_ON_RESUME",
    "LAYER_SIZES_TEXT",
    "MAX_BATCH_SIZE",
    "MAX_EVAL_EPISODES",
    "MAX_HIDDEN_LAYERS",
    "MAX_HIDDEN_WEIGHTS",
    "MAX_LAYER_WIDTH",
    "MAX_PHASE_TRANSITIONS",
    "MAX_TORCH_THREADS",
    "MAX_UPDATES_PER_EPISODE",
    "SECTIONS",
    "ConfigModel",
    "CoverageConfig",
    "DuplicateKey",
    "LayerSizes",
    "RunConfig",
    "ScheduleConfig",
    "applies_when",
    "build_config",
    "changes_since_saved",
    "differences",
    "differences_text",
    "dump_for_file",
    "echoed_value",
    "flatten",
    "load_config_file",
    "merge",
    "parse_set",
    "parse_track",
    "parse_value",
    "population_key",
    "preset_value_sets",
    "refuse_inapplicable",
    "refuse_misfit_schedule",
    "resolve",
    "same_trial",
    "schedule_misfits",
    "set_dotted",
    "toml_value",
    "trial_differences",
    "trial_identity",
    "validate_config",
    "validate_section",
    "value_set_notes",
]
