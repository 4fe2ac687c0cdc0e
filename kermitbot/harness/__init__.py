"""What the tests, the benchmarks and the screenshots share to run the real server: a live
server in a thread, a TCP proxy that can cut a connection, a client that measures latency,
and the browser drivers."""
