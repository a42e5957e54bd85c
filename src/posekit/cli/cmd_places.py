"""``posekit places IMAGES_DIR``: appearance-based loop closure (FAB-MAP, Chow–Liu tree)."""

from __future__ import annotations

import argparse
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
)

EXAMPLES = """\
  posekit places ../shared/data/places/rtabmap_corridor_loop/images --train-first 40 \\
      --truth ../shared/data/places/rtabmap_corridor_loop/samples_GT.bmp
  posekit places IMAGES --train TRAIN_DIR --method tfidf -o out/
  posekit places IMAGES --vocabulary words.npz          reuse a vocabulary (feature type is checked)
  posekit places IMAGES --set pipeline.geometric.min_inliers=15 --no-plot
"""


def register(subparsers) -> None:
    """Add ``posekit places`` to ``subparsers``."""
    parser = add_subcommand(
        subparsers, "places", help="detect loop closures in an image sequence (FAB-MAP / TF-IDF)",
        description="Quantise local features into visual words, learn a Chow-Liu tree, run FAB-MAP over "
                    "the sequence and verify closures with a fundamental-matrix check. Writes the "
                    "probability matrix (.npy, .csv), accepted closures (CSV), a PNG of the matrix and, "
                    "with --truth, precision/recall of every method.",
        examples=EXAMPLES,
    )
    parser.add_argument("images", type=Path, metavar="IMAGES_DIR", help="folder of the image sequence")
    parser.add_argument("--train", type=Path, metavar="DIR",
                        help="folder of training images (default: first half of IMAGES_DIR)")
    parser.add_argument("--train-first", type=int, metavar="N", help="train on the first N images of IMAGES_DIR")
    parser.add_argument("--method", choices=["fabmap", "naive_bayes", "tfidf"], default=None,
                        help="score matrix written and drawn (setting method; default fabmap)")
    parser.add_argument("--features", default=None,
                        help="auto (SURF if available, else SIFT), surf, sift (setting pipeline.features.kind)")
    parser.add_argument("--words", type=int, default=None, metavar="N",
                        help="vocabulary size (setting pipeline.n_words; default 1000)")
    parser.add_argument("--vocabulary", type=Path, metavar="FILE",
                        help="load (or, if absent, save) the vocabulary here")
    add_truth_argument(parser, help="ground-truth matrix (image, .npy) or CSV of 1-based pairs")
    parser.add_argument("--threshold", type=float, default=None, metavar="P",
                        help="posterior needed for a closure (setting pipeline.accept_probability; default 0.5)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the vocabulary clustering (setting pipeline.seed; default 0)")
    add_settings_arguments(parser, set_example="pipeline.fabmap.exclude_recent=20")
    add_plot_argument(parser, what="probabilities.png")
    add_output_argument(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Detect the loop closures; print recall at precision 1 and closures of each method."""
    from rich.table import Table

    from posekit.apps import places as app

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
