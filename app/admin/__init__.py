"""The experimenter's admin: accounts, experiments, recruitment links, live monitor, data."""
