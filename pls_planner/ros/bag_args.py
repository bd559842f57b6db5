"""The arguments of ``pls bag`` and ``python -m pls_planner.ros.bags`` (rclpy-free, so that
``pls`` builds its parser without ROS)."""

from __future__ import annotations

import argparse

__all__ = ["add_bag_arguments"]


def add_bag_arguments(ap: argparse.ArgumentParser) -> None:
    """The ``record`` and ``replay`` subcommands (``python -m pls_planner.ros.bags``, ``pls bag``)."""
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="record topics (default: all) into a new MCAP bag until Ctrl-C")
    r.add_argument("--out", required=True)
    r.add_argument("topics", nargs="*", help="topic names (types are looked up on the graph; a topic not there yet "
                                             "is recorded from when it appears)")
    p = sub.add_parser("replay", help="play a bag with its original timing")
    p.add_argument("bag")
    p.add_argument("--topics", nargs="*", default=None)
    p.add_argument("--rate", type=float, default=1.0)
    p.add_argument("--clock", type=float, nargs="?", const=40.0, default=0.0, metavar="HZ",
                   help="publish /clock from the bag's time at HZ (40 when given without a value), as "
                        "ros2 bag play --clock; header stamps are then left as recorded")
    p.add_argument("--loop", type=int, default=1, metavar="N", help="play the bag N times in a row")
    p.add_argument("--record-out", default=None, help="record every topic meanwhile into this bag")
