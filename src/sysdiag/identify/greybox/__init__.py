"""Grey-box models: continuous matrices written as expressions of named physical parameters."""
