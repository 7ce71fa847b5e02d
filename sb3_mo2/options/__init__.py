"""The option model: HO2 inference (:mod:`.inference`), the networks pi^C / pi^L / beta (:mod:`.networks`),
:class:`~sb3_mo2.options.policy.OptionPolicy` (save / load, the numpy options protocol of OptionEnv), the
option-transition model p~T (:mod:`.transition_model`), the scripted corridor options (:mod:`.corridor`) and option
availability rules for options without initiation sets (:mod:`.availability`)."""
