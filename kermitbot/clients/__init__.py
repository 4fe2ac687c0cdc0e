"""Python clients of the live protocol: the page's side of it (``protocol``), bots that take
part over real websockets (``bots``) and the load generator (``loadtest``)."""
