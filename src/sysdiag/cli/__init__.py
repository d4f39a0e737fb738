"""The sysdiag command line (click). Thin: parse, load config, call the core, write, print."""
