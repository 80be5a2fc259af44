"""The algorithm core: pure functions over plain data (no sockets, clocks, files or
middleware). The paper's Alg. 1 and Alg. 2 and everything they need."""
