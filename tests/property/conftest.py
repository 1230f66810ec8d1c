"""Hypothesis profiles of the property tests (registered here, picked by ``ASANET_HYPOTHESIS_PROFILE``).

- ``ci`` (default): derandomized (the same examples on every run and machine), a bounded count
  per test, no example database, so ``scripts/test.sh`` stays fast and reproducible.
- ``long``: derandomized too, 25 times the examples, for local runs:
  ``ASANET_HYPOTHESIS_PROFILE=long PYTHONPATH=python .venv/bin/python -m pytest -q tests/property``.

``--hypothesis-show-statistics`` prints how many examples each test tried.
"""

import os

from hypothesis import HealthCheck, settings

_COMMON = dict(
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile("ci", max_examples=40, **_COMMON)
settings.register_profile("long", max_examples=1000, **_COMMON)
settings.load_profile(os.environ.get("ASANET_HYPOTHESIS_PROFILE", "ci"))
