"""Entry script for `ray submit deploy/cluster.yaml deploy/submit.py -- <boss bootstrap args>`.

`ray submit` copies this file to the head node and runs it there with the arguments after
`--`; it joins the running cluster and starts `boss bootstrap household <args>`, whose actors
Ray spreads over the nodes. The household env is implied; `--ray-address auto` is added unless
given.
"""

import sys


def main(argv: list[str]) -> int:
    from boss.cli import main as boss

    args = list(argv)
    if args[:1] == ["household"]:
        args = args[1:]
    if "--ray-address" not in args:
        args += ["--ray-address", "auto"]
    return boss(["bootstrap", "household", *args])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
