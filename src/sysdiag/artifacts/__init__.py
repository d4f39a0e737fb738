"""Reading and writing sysdiag artifacts: envelope, deterministic JSON, atomic writes, datasets."""
