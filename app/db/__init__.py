"""The data layer: typed SQLAlchemy 2 models, engine and sessions, migrations at start."""
