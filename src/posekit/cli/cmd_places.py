"""``posekit places``: visual place recognition between two traverses or loop closures in one.

``posekit places --reference DIR --query DIR`` (or ``posekit places REF_DIR --query DIR``)
matches a second traverse against a first; ``posekit places IMAGES_DIR`` finds loop closures in
one sequence.  Both run the whole-image job (:mod:`posekit.apps.places_vpr`: HOG, CoHOG, TF-IDF,
FAB-MAP or their fusion, SeqSLAM, the precision gate), except a loop run (no ``--query`` /
``--reference`` / ``--sequence``) with ``--method fabmap``, ``naive_bayes`` or ``tfidf``, or with
no ``--method`` but ``--train``, ``--train-first``, ``--vocabulary``, ``--threshold`` or a
``--set`` / ``--config`` key only its settings have (e.g. ``pipeline.geometric.min_inliers``),
which runs the FAB-MAP loop-closure job (:mod:`posekit.apps.places`).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from posekit.cli.common import (
    add_output_argument,
    add_plot_argument,
    add_settings_arguments,
    add_subcommand,
    add_truth_argument,
    bars,
    console,
    load_settings,
    non_negative_int,
    parse_set_items,
    positive_int,
    probability,
)
from posekit.config import read_yaml_mapping
from posekit.errors import UsageError

EXAMPLES = """\
  posekit places --reference ../shared/data/places/nordland_64x32/summer \\
      --query ../shared/data/places/nordland_64x32/winter --truth aligned
  posekit places --reference REF --query QUERY --method cohog --sequence 0 --truth pairs.csv --tolerance 2
  posekit places ../shared/data/places/rtabmap_corridor_loop/images \\
      --truth ../shared/data/places/rtabmap_corridor_loop/samples_GT.bmp --gate 3    # whole-image loop job
  posekit places ../shared/data/places/rtabmap_corridor_loop/images --train-first 40 \\
      --truth ../shared/data/places/rtabmap_corridor_loop/samples_GT.bmp             # FAB-MAP loop job
  posekit places IMAGES --train TRAIN_DIR --method tfidf -o out/        # FAB-MAP loop job
  posekit places IMAGES --vocabulary words.npz   # FAB-MAP job: reuse a vocabulary (feature type is checked)
  posekit places IMAGES --set pipeline.geometric.min_inliers=15 --no-plot  # FAB-MAP job's geometric check
  posekit places IMAGES --set pipeline.exclude_recent=20 --gate 0         # whole-image loop job
"""


def register(subparsers) -> None:
    """Add ``posekit places`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "places", help="visual place recognition: two traverses, or loop closures in one sequence",
        description="Match a query traverse against a reference traverse (--reference DIR --query DIR), or "
                    "every image of one sequence against its earlier images (IMAGES_DIR), with whole-image "
                    "HOG, CoHOG, TF-IDF, FAB-MAP or their fusion (default: HOG+CoHOG+TF-IDF), SeqSLAM "
                    "sequence matching (--sequence, default 15) and an optional fundamental-matrix gate "
                    "(--gate K). Writes similarity.npy (query x reference), matches.csv and, with --truth, "
                    "recall@1/5/10, recall at 100 percent precision, AUC-PR and pr_curve.png. "
                    "IMAGES_DIR (no --query/--sequence) with --method fabmap, naive_bayes or tfidf, or with no "
                    "--method but --train, --train-first, --vocabulary, --threshold or a --set/--config key "
                    "of its settings (method, pipeline.fabmap.*, pipeline.geometric.*, ...), runs the FAB-MAP "
                    "loop-closure job instead (vocabulary options, closures.csv, probabilities.png).",
        examples=EXAMPLES,
    )
    parser.add_argument("images", type=Path, metavar="IMAGES_DIR", nargs="?", default=None,
                        help="folder of the image sequence (loop mode), or the reference folder with --query")
    parser.add_argument("--reference", type=Path, metavar="DIR", default=None,
                        help="folder of the reference traverse (the map); with --query")
    parser.add_argument("--query", type=Path, metavar="DIR", default=None,
                        help="folder of the query traverse, matched against the reference images")
    parser.add_argument("--sequence", type=non_negative_int, default=None, metavar="N",
                        help="SeqSLAM sequence length, 0 off (setting pipeline.seqslam.length)")
    parser.add_argument("--tolerance", type=non_negative_int, default=None, metavar="N",
                        help="frames a match may be off a truth pair and be right (setting tolerance; default 2)")
    parser.add_argument("--gate", type=non_negative_int, default=None, metavar="K",
                        help="fundamental-matrix check of the top K references, 0 off "
                             "(setting pipeline.gate.top_k)")
    parser.add_argument("--train", type=Path, metavar="DIR",
                        help="FAB-MAP job: folder of training images (default: first half of IMAGES_DIR)")
    parser.add_argument("--train-first", type=positive_int, metavar="N",
                        help="FAB-MAP job: train on the first N images of IMAGES_DIR")
    parser.add_argument("--method", choices=["fusion", "hog", "cohog", "tfidf", "fabmap", "naive_bayes"],
                        default=None, help="place-recognition method (setting pipeline.method; default fusion "
                                           "of HOG, CoHOG and TF-IDF)")
    parser.add_argument("--features", default=None,
                        help="auto (SURF if available, else SIFT), surf, sift (setting pipeline.bow.features.kind; "
                             "FAB-MAP job: pipeline.features.kind)")
    parser.add_argument("--words", type=positive_int, default=None, metavar="N",
                        help="vocabulary size (setting pipeline.bow.n_words; FAB-MAP job: pipeline.n_words)")
    parser.add_argument("--vocabulary", type=Path, metavar="FILE",
                        help="FAB-MAP job: load (or, if absent, save) the vocabulary here")
    add_truth_argument(parser, help="ground truth: 'aligned' (query k = reference k), CSV of 1-based "
                                    "query,reference pairs, or a matrix (image, .npy)")
    parser.add_argument("--threshold", type=probability, default=None, metavar="P",
                        help="FAB-MAP job: posterior needed for a closure (setting pipeline.accept_probability; "
                             "default 0.5)")
    parser.add_argument("--seed", type=non_negative_int, default=None,
                        help="seed of the vocabulary clustering (setting pipeline.bow.seed; FAB-MAP job: "
                             "pipeline.seed; default 0)")
    add_settings_arguments(parser, set_example="pipeline.fabmap.exclude_recent=20")
    add_plot_argument(parser, what="pr_curve.png and similarity.png (FAB-MAP job: probabilities.png)")
    add_output_argument(parser)
    parser.set_defaults(func=run)


_FABMAP_JOB = ("fabmap", "naive_bayes", "tfidf")


def _is_setting(obj: object, dotted: str) -> bool:
    """Whether ``dotted`` (``a.b.c``) names a field of the settings dataclass ``obj``."""
    for part in dotted.split("."):
        if not (dataclasses.is_dataclass(obj) and part in {f.name for f in dataclasses.fields(obj)}):
            return False
        obj = getattr(obj, part)
    return True


def _leaf_keys(mapping: dict, prefix: str = "") -> list[str]:
    """The dotted keys of the leaves of a nested mapping (a ``--config`` file)."""
    keys: list[str] = []
    for key, value in mapping.items():
        dotted = f"{prefix}{key}"
        keys += _leaf_keys(value, dotted + ".") if isinstance(value, dict) and value else [dotted]
    return keys


def _fabmap_only_keys(args: argparse.Namespace) -> list[str]:
    """The ``--set`` / ``--config`` keys that only the FAB-MAP loop job's settings have."""
    from posekit.apps.places import PlacesSettings
    from posekit.apps.places_vpr import PlacesVprSettings

    keys = list(parse_set_items(getattr(args, "set", None) or []))
    if getattr(args, "config", None) is not None:
        keys += _leaf_keys(read_yaml_mapping(args.config, "settings file") or {})
    fabmap, vpr = PlacesSettings(), PlacesVprSettings()
    return [k for k in keys if _is_setting(fabmap, k) and not _is_setting(vpr, k)]


def _uses_fabmap_job(args: argparse.Namespace) -> bool:
    """The FAB-MAP loop job for a loop run (IMAGES_DIR, no --query/--reference/--sequence) with a
    FAB-MAP method, or with no --method but a FAB-MAP option (--train, --train-first,
    --vocabulary, --threshold) or a ``--set`` / ``--config`` key only that job has."""
    if args.reference is not None or args.query is not None or args.sequence is not None:
        return False
    if args.method is not None:
        return args.method in _FABMAP_JOB
    if any(v is not None for v in (args.train, args.train_first, args.vocabulary, args.threshold)):
        return True
    return bool(_fabmap_only_keys(args))


def run(args: argparse.Namespace) -> int:
    """Run the whole-image job or the FAB-MAP loop job (see :func:`_uses_fabmap_job`)."""
    if not _uses_fabmap_job(args):
        return _run_vpr(args)
    return _run_fabmap(args)


def _run_vpr(args: argparse.Namespace) -> int:
    """Match the traverses (or the loop); print the VPR scores."""
    from rich.table import Table

    from posekit.apps import places_vpr as app

    reference = args.reference if args.reference is not None else args.images
    if reference is None or (args.reference is not None and args.images is not None):
        raise UsageError("posekit places: give IMAGES_DIR, or --reference DIR with --query DIR")
    if args.method == "naive_bayes":
        raise UsageError("posekit places: naive_bayes is a FAB-MAP loop method (no --reference/--query/--sequence)")
    fabmap_only = [flag for flag, value in (("--train", args.train), ("--train-first", args.train_first),
                                            ("--vocabulary", args.vocabulary), ("--threshold", args.threshold))
                   if value is not None]
    if fabmap_only:
        raise UsageError(f"posekit places: {', '.join(fabmap_only)} belong to the FAB-MAP loop job "
                         "(IMAGES_DIR without --query/--reference/--sequence, and --method fabmap, naive_bayes, "
                         "tfidf or none)")
    settings = load_settings(app.PlacesVprSettings, args, {
        "pipeline.method": args.method, "pipeline.seqslam.length": args.sequence, "tolerance": args.tolerance,
        "pipeline.gate.top_k": args.gate, "pipeline.bow.features.kind": args.features,
        "pipeline.bow.n_words": args.words, "pipeline.bow.seed": args.seed})
    summary = app.run_places_vpr(reference, args.query, truth=args.truth, settings=settings, output=args.output,
                                 bars=bars(args), plot=args.plot)
    if not args.quiet:
        con = console()
        title = (f"{summary.method}, sequence {summary.sequence}: {summary.queries} queries vs "
                 f"{summary.references} references ({summary.mode})")
        if summary.scores is not None:
            table = Table(title=title)
            for col in ("matches", "recall@1", "recall@5", "recall@10", "recall@100%P", "AUC-PR"):
                table.add_column(col)
            rows = [("best match", summary.scores)]
            rows += [("gated", summary.scores["gated"])] if "gated" in summary.scores else []
            for name, sc in rows:
                table.add_row(name, *[f"{sc[k]:.3f}" if k in sc else "" for k in
                                      ("recall_at_1", "recall_at_5", "recall_at_10", "recall_at_100p", "auc_pr")])
            con.print(table)
        else:
            con.print(title)
        if summary.skipped:
            con.print(f"skipped {summary.skipped} unreadable image file(s) (listed in the log and metrics.json)")
        con.print(f"results: {summary.results}")
    return 0


def _run_fabmap(args: argparse.Namespace) -> int:
    """Detect the loop closures; print recall at precision 1 and closures of each method."""
    from rich.table import Table

    from posekit.apps import places as app

    if args.images is None:
        raise UsageError("posekit places: give IMAGES_DIR")
    settings = load_settings(app.PlacesSettings, args, {
        "method": args.method, "pipeline.features.kind": args.features, "pipeline.n_words": args.words,
        "pipeline.accept_probability": args.threshold, "pipeline.seed": args.seed})
    summary = app.run_places(args.images, train=args.train, train_first=args.train_first, truth=args.truth,
                             vocabulary=args.vocabulary, settings=settings, output=args.output, bars=bars(args),
                             plot=args.plot)
    if not args.quiet:
        table = Table(title=f"loop closures in {summary.images} ({summary.feature}, {summary.words} words)")
        for col in ("method", "recall at precision 1.0", "closures accepted"):
            table.add_column(col)
        for name, row in summary.methods.items():
            table.add_row(name, "" if row.get("recall_at_p1") is None else f"{row['recall_at_p1']:.3f}",
                          "" if row.get("accepted") is None else str(row["accepted"]))
        con = console()
        con.print(table)
        con.print(f"results: {summary.results}")
    return 0
