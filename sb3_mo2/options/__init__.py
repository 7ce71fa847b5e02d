"""The option model: HO2 inference (:mod:`.inference`), the networks pi^C / pi^L / beta (:mod:`.networks`),
:class:`~sb3_mo2.options.policy.OptionPolicy` (save / load, the numpy options protocol of OptionEnv) and the
option-transition model p~T (:mod:`.transition_model`)."""
