"""What the commands print for a person: rich tables built from results (no numerics), and
the one number formatter they share (:mod:`sysdiag.cli.views.format`)."""
