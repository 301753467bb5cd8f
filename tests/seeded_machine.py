"""Run a Hypothesis state machine as many short examples under a fixed seed: the same steps
on every run and Blender version, so the per-rule counts the tests assert are stable."""

from __future__ import annotations

from hypothesis import HealthCheck, settings
from hypothesis import seed as fixed_seed
from hypothesis.stateful import RuleBasedStateMachine, run_state_machine_as_test


def run_seeded(
    machine: type[RuleBasedStateMachine], examples: int, steps_per_example: int, seed: int
) -> None:
    """``examples`` examples of ``steps_per_example`` steps of ``machine``, drawn from ``seed``."""
    # Hypothesis reads the seed from the machine's factory, not from a wrapping function.
    factory = fixed_seed(seed)(lambda: machine())
    run_state_machine_as_test(
        factory,
        settings=settings(
            max_examples=examples,
            stateful_step_count=steps_per_example,
            deadline=None,
            derandomize=False,
            database=None,
            suppress_health_check=list(HealthCheck),
        ),
    )
