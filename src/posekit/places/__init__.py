"""Appearance-based place recognition and loop closure (``designs/000`` §Loop Closure).

Local features (:mod:`.features`) are quantised into visual words (:mod:`.vocabulary`); a
Chow–Liu tree (:mod:`.chow_liu`) models how words co-occur; FAB-MAP (:mod:`.fabmap`) infers
which known place (or a new one) an image comes from, and a fundamental-matrix check
(:mod:`.geometric`) verifies a loop closure before it is accepted.  A DBoW2-style TF-IDF
scorer (:mod:`.tfidf`) is the baseline; :mod:`.evaluate` scores either against ground truth.

Visual place recognition in unseen places shares one interface, images → descriptors → a
query × reference similarity matrix (:mod:`.similarity`): whole-image HOG (:mod:`.hog`), CoHOG
(:mod:`.cohog`), FAB-MAP and TF-IDF as matrices (:mod:`.bow_similarity`) and their fusion;
SeqSLAM sequence matching on any of them (:mod:`.seqslam`); the fundamental-matrix check of the
top-k references (:mod:`.precision_gate`); VPR-Bench scores (:mod:`.vpr_metrics`); two traverses
or one loop sequence (:mod:`.traverse`); folders with bad files (:mod:`.image_set`).
"""
