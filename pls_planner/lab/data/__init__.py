"""Data the learned layer is trained and judged on: the labelled dataset (:mod:`.dataset`), the
proposal labels (:mod:`.proposal_dataset`), problem sets (:mod:`.problem_sets`) and the scene
families they are drawn from (:mod:`.scene_families`)."""
