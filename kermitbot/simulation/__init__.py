"""Simulated studies, in-process: many sessions on every core (``batch``) and whole simulated
experiments written to the database by the live study's own rules (``study``)."""
