"""Shared fixtures: the shipped path-tracing rule set and its engine, built once per session."""

from pathlib import Path

import pytest

from magarro.rules.engine import FuzzyEngine
from magarro.rules.expert import PATHTRACING_RULES, Expert

HERE = Path(__file__).parent
CAUTIOUS_RULES = HERE / "cautious.rules"


@pytest.fixture(scope="session")
def engine() -> FuzzyEngine:
    return FuzzyEngine.from_file(PATHTRACING_RULES)


@pytest.fixture(scope="session")
def expert(engine) -> Expert:
    return Expert(engine)


@pytest.fixture(scope="session")
def cautious_expert() -> Expert:
    return Expert.from_file(CAUTIOUS_RULES)
