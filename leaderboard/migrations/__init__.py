"""Alembic migrations of the site database (env.py, versions/); run by `realim leaderboard upgrade`."""
