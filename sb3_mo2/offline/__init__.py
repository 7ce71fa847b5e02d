"""Offline option discovery: the objectives (:mod:`.objectives`), the HO2 / HO2-lim / MO2 trainer (:mod:`.trainer`),
metrics (:mod:`.metrics`) and YAML configs (:mod:`.config`)."""
