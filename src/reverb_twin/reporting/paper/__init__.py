"""What belongs to the paper rather than to REVERB in general: its reported numbers, its
acceptance checks and its parameter table (:mod:`.checks`, :mod:`.parameters`). The generic
report (:mod:`reverb_twin.reporting.report`) adds these sections to results of the paper's
scenario."""
