"""``python -m schedgen.cli``: the same entry point as the ``schedgen`` console script."""

from schedgen.cli import app

app()
