"""``cls-env spec``: write the nominal feel specification of a spring profile.

The spec (:class:`cls_env.feel_spec.FeelSpec`) is the reference of every verdict: the
required spring, damping map, mass, friction, weight and the tolerances of each check. Write
the paper's nominal one, edit it to the aircraft's required feel, and pass it back with
``--spec FILE`` to ``fly``, ``qualify`` and ``tune`` (JSON is written; TOML is read too).

Examples::

    cls-env spec --profile fly-by-wire --out fbw-spec.json
    cls-env spec --profile classic            # print it
"""

from __future__ import annotations

import argparse
import json
import sys

PROFILE_CHOICES = ("fly-by-wire", "nextgen", "classic")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "spec",
        help="write the nominal feel spec of a profile (the reference of fly, qualify and tune)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--profile",
        choices=PROFILE_CHOICES,
        default="fly-by-wire",
        help="spring profile (default: %(default)s)",
    )
    p.add_argument(
        "--friction",
        type=float,
        default=1.0,
        metavar="N",
        help="required dynamic friction at the FRP (default: %(default)s N)",
    )
    p.add_argument(
        "--out", metavar="FILE", default=None, help="JSON file to write (default: print to stdout)"
    )

    def _run(a: argparse.Namespace) -> int:
        from cls_env.feel_spec import FeelSpec

        try:
            spec = FeelSpec.nominal(a.profile, friction_N=a.friction)
            if a.out is None:
                print(json.dumps(spec.to_dict(), indent=2))
            else:
                path = spec.save(a.out)
                print(f"wrote {path}: {spec.describe()}", file=sys.stderr)
        except ValueError as exc:
            p.error(str(exc))
        return 0

    p.set_defaults(func=_run)
