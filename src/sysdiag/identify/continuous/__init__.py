"""Continuous-time identification: s-domain transfer functions from sampled data (SRIVC + PEM)."""
