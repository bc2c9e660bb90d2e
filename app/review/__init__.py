"""The Review workspace: stored sessions (recordings folder + the SQLite catalog)."""
