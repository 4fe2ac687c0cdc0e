"""Batch tools that use the study server from outside: simulated bots that take part over
real websockets (``bots``), the load generator (``loadtest``) and the simulation driver that
writes whole simulated experiments (``simulate``). The ``kermitbot`` command runs them."""
