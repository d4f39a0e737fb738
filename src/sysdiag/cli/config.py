"""``sysdiag config``: check a config file, print the JSON schema."""

from __future__ import annotations

import click

from sysdiag.cli.options import Output, output_options, set_option


@click.group("config")
def config():
    """Check experiment configs and show their schema.

    \b
    $ sysdiag config check configs/nozzle.yaml
    $ sysdiag config schema > sysdiag-config.schema.json
    """


@config.command("check")
@click.argument("path", type=click.Path(dir_okay=False))
@set_option
@output_options
def check(path, overrides, out: Output):
    """Validate a config file; exit 2 with the dotted key and a hint when it is wrong.

    \b
    $ sysdiag config check configs/nozzle.yaml
    $ sysdiag config check configs/nozzle.yaml --set acquire.seed=4 --json
    """
    from sysdiag.config.loader import load_config
    from sysdiag.config.schema import dump_section

    cfg = load_config(path, list(overrides))
    every = [field.alias or name for name, field in type(cfg).model_fields.items()]
    given = [field.alias or name for name, field in type(cfg).model_fields.items()
             if name in cfg.model_fields_set]  # fmt: skip
    experiments = sorted(cfg.acquire.experiments)
    if out.json:
        out.result_json(
            {
                "file": path,
                "valid": True,
                "sections_in_file": given,
                "sections_validated": every,
                "experiments": experiments,
                "config": dump_section(cfg),
            }
        )
        return
    if out.verbosity < 0:
        return
    defaults = [s for s in every if s not in given]
    click.echo(f"{path}: valid")
    click.echo(f"  sections checked from the file: {', '.join(given) or 'none'}")
    click.echo(f"  sections at their defaults: {', '.join(defaults) or 'none'}")
    if experiments:
        click.echo(f"  experiments: {', '.join(experiments)}")


@config.command("schema")
def schema():
    """Print the JSON schema of a config file on stdout.

    \b
    $ sysdiag config schema > sysdiag-config.schema.json
    """
    from sysdiag.artifacts.jsonio import dumps
    from sysdiag.config.schema import config_json_schema

    click.echo(dumps(config_json_schema()), nl=False)
