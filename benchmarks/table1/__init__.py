"""The paper's Table 1 in simulation (``retinav bench``): ``config`` says what a run does, ``runs`` flies
it, ``stats`` and ``report`` turn its rows into bench.json and BENCH.md, ``figures`` draws them and ``cli``
is the command line."""
