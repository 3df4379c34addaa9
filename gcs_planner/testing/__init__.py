"""Test hooks of the ground station, apart from the product: failures injected on purpose
(:mod:`~gcs_planner.testing.faults`) and hostile traffic (:mod:`~gcs_planner.testing.flood`).
Runs take a :class:`~gcs_planner.testing.faults.FaultInjection` only from a test, a benchmark or
a study of the failure policy; no configuration reaches either."""
