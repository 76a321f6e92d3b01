"""Orchestration: chunks of the grid, worker processes or Dask, resume, and the pipeline calls.

This layer sits above the stages and imports them; nothing below it imports this package.
"""
