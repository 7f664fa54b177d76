"""The paper's experiments and the studies beyond them: Table I, the sensitivity sweeps, the
baselines, the report and its figures."""
