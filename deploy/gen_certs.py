"""Make the credentials and configs of a secured evofleet fleet (see deploy/README.md).

    python deploy/gen_certs.py --out fleet --run reaching-A-s1 \\
        --router-host router.lan --router-host 10.0.0.5 --workers 4 --agent arm1

writes ``fleet/certs/`` (a new CA, one certificate and key per component, ``users.txt`` with a
random password each) and ``fleet/<user>.json5``: the router's config from
deploy/router/router.json5 and one client config per component, with paths, run id and
passwords filled in. Copy to each host ``ca.pem``, its own certificate, key and config; the
router hosts also get ``router.pem``, ``router-key.pem`` and ``users.txt``. ``ca-key.pem``
stays offline: it is what issues new certificates.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from evofleet._certs import write_fleet

TEMPLATES = Path(__file__).resolve().parent / "router"
TEMPLATE_AGENTS = ("arm1",)
"""Agents the shipped router.json5 has access rules for."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="directory to write into")
    parser.add_argument("--run", required=True, help="run id the workers may work for")
    parser.add_argument("--router-host", action="append", required=True, metavar="HOST",
                        help="DNS name or IP address the router is dialled at (repeatable; "
                        "the first one goes into the client configs)")
    parser.add_argument("--workers", type=int, default=2, help="number of workers (default 2)")
    parser.add_argument("--agent", action="append", default=[], metavar="NAME",
                        help="a robot agent's name (repeatable)")
    parser.add_argument("--certs-path", metavar="PATH",
                        help="where certs/ will lie on the hosts (default: where it is "
                        "written), e.g. /etc/evofleet/certs")
    args = parser.parse_args(argv)
    if (args.out / "certs" / "ca.pem").exists():
        print(f"gen_certs: {args.out}/certs already holds a CA; choose another --out, or "
              "remove it to start over (every certificate it issued stops working)",
              file=sys.stderr)
        return 2
    if args.workers < 1:
        print("gen_certs: a fleet needs at least one worker (--workers 1)", file=sys.stderr)
        return 2
    users = ["coordinator", "memo", "monitor",
             *[f"worker-{i}" for i in range(1, args.workers + 1)],
             *[f"agent-{name}" for name in args.agent]]
    configs = write_fleet(args.out, TEMPLATES, args.run, args.router_host, users,
                          certs_path=args.certs_path)
    for user, path in configs.items():
        print(f"{user:<14} {path}")
    for name in sorted(set(args.agent) - set(TEMPLATE_AGENTS)):
        print(f"gen_certs: agent {name}: add its rules, subject and policy to "
              f"{configs['router']} (copy those of arm1; see deploy/README.md)",
              file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
