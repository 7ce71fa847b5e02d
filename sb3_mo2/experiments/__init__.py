"""The paper's experiments as library code: the commands behind ``sb3-mo2 transfer`` and the ``benchmarks/`` scripts.

- :mod:`.transfer`: the online transfer experiment (Figure 4) as a Python API (``TransferSettings``,
  ``run_transfer``: MPO over frozen options or flat SAC / TQC / HO2 baselines, on any Gymnasium env) and its commands:
  the periodic evaluation callback, route statistics, summaries over seeds;
- :mod:`.offline`: the offline experiment flow (train one method and seed from a config with
  :class:`sb3_mo2.offline.run.OfflineRun`, measure, summarise) and the rule that selects the packaged options;
- :mod:`.information`: what learnt options encode (mutual information with the maze cell and the heading);
- :mod:`.exploration`: random-controller exploration depth of option sets; :mod:`.ant_flips`: ant options run alone;
- :mod:`.figures`: the shared method colours and the Figure 4 plot.

Nothing is imported here: each module imports torch and gymnasium only when it is used.
"""
