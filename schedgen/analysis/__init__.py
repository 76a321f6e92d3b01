"""Analysis of a designed schedule: stability margins (:mod:`~schedgen.analysis.margins`) and the
between-node check (:mod:`~schedgen.analysis.check`).

The package itself re-exports nothing: the configuration layer imports the margin settings
(:mod:`schedgen.analysis.margins.spec`), while :mod:`~schedgen.analysis.check` reads
configurations, so binding ``check`` here would tie the two into a cycle.
"""

__all__: list[str] = []
