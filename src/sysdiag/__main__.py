from sysdiag.cli.main import entry

entry()
