"""The lab: what re-runs, measures and breaks the car (lockstep evaluation, exploration, benchmarks, fault
injection, fuzzing, forecaster training). It may import anything; nothing in the car's runtime imports it
(docs/architecture.md)."""
