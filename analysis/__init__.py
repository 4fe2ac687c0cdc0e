"""Analysis of Kermitbot experiments: exclusions, metrics, the papers' statistics,
post-training tests, figures and reports. Reads the database or an export; uses ``agent`` to
replay agents."""
