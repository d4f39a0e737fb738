"""Experiment configs: the shared strict base, the ``system:`` block, the aggregate schema of every
command's section, YAML + ``--set`` loading, and one-line error messages.
"""

import lazy_loader

__getattr__, __dir__, __all__ = lazy_loader.attach(
    __name__,
    submod_attrs={
        "base": ["StrictModel"],
        "system": ["ChannelSpec", "SystemConfig"],
        "schema": ["CONFIG_SCHEMA_VERSION", "SysdiagConfig", "config_json_schema", "dump_section"],
        "loader": ["apply_overrides", "load_config", "read_yaml", "validate_config"],
        "messages": ["did_you_mean"],
    },
)
