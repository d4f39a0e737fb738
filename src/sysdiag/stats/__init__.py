"""Statistical tests shared by validation and diagnosis: residual whiteness, multiple testing."""
