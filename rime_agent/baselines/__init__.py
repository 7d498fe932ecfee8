"""What the paper's other PbRL baselines add to the shared PEBBLE pipeline, one module each.

- :mod:`~rime_agent.baselines.surf`: SURF's pseudo-labels on unlabelled pairs and temporal cropping;
- :mod:`~rime_agent.baselines.rune`: RUNE's exploration bonus, the ensemble's std with a decaying weight;
- :mod:`~rime_agent.baselines.mrn`: MRN's bi-level reward update through a pseudo-updated critic.

Everything else (SAC, pre-training, query selection, the reward ensemble and its training loop) is the
agent's own, so a baseline differs from PEBBLE by exactly what is in its module; the switches that turn
them on are in :mod:`rime_agent.algorithms` (``surf``, ``rune``, ``mrn`` and the ``+rime`` combinations).
"""
