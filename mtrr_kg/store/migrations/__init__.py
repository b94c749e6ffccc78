"""Alembic migrations of the history schema (shipped in the package, run by ``History(url)``)."""
