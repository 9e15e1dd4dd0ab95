"""Configuration: TOML -> validated, frozen settings (the only place that reads config files)."""
from .load import seed_config_text, config_from_dict, default_config, load_config, loads_config
from .tables import (BACKENDS, BASELINES, INTEGRATORS, REFERENCE_SIGNALS, CheckConfig, Config, ControllerConfig,
                     PlantConfig, ReferenceConfig, RequirementsConfig, ScheduleConfig, SimulationConfig, UncertaintyConfig, UnmodelledConfig, as_laws,
                     law_names, require_config)

__all__ = ["seed_config_text", "config_from_dict", "default_config", "load_config", "loads_config", "BACKENDS",
           "BASELINES", "RequirementsConfig", "INTEGRATORS", "REFERENCE_SIGNALS", "CheckConfig", "Config", "ControllerConfig", "PlantConfig",
           "ReferenceConfig", "ScheduleConfig", "SimulationConfig", "UncertaintyConfig", "UnmodelledConfig", "law_names",
           "as_laws", "require_config"]
