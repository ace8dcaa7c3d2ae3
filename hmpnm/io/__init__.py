"""Files hmpnm writes: atomic writes (:mod:`.atomic`), a run's output folder
(:mod:`.outputs`) and figures by what they show (:mod:`.figures`)."""
