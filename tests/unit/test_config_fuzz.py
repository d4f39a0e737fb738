"""Property tests: whatever a config file or --set holds, loading raises only ConfigError."""

from __future__ import annotations

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sysdiag.config.loader import load_config
from sysdiag.errors import ConfigError

KEYS = [
    "system",
    "acquire",
    "ts",
    "inputs",
    "plant",
    "type",
    "sdof",
    "m",
    "k",
    "c",
    "noise",
    "snr_db",
    "excitation",
    "prbs",
    "amplitude",
    "duration",
    "seed",
    "faults",
    "kind",
    "import",
    "path",
    "experiments",
    "schema_version",
    "x",
]

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10, 10),
    st.floats(allow_nan=True),
    st.text(max_size=8),
    st.sampled_from(KEYS),
)
trees = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(KEYS), inner, max_size=4)
    ),
    max_leaves=20,
)


def _load_only_config_errors(path, overrides=()):
    try:
        load_config(path, list(overrides))
    except ConfigError as exc:
        assert exc.exit_code == 2
        assert "\n" not in exc.one_line()


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(tree=trees)
def test_random_yaml_trees(tmp_path, tree):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(tree))
    _load_only_config_errors(p)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(blob=st.binary(max_size=512))
def test_random_bytes(tmp_path, blob):
    p = tmp_path / "c.yaml"
    p.write_bytes(blob)
    _load_only_config_errors(p)


@settings(max_examples=100, deadline=None)
@given(items=st.lists(st.text(max_size=30), max_size=3))
def test_random_overrides(items):
    _load_only_config_errors(None, items)
