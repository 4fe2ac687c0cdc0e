"""The study's records and rules, importable without the web stack: the server and the analysis
both read them, and the analysis depends on nothing of the server."""
