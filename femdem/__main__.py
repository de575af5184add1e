"""Command line: ``python -m femdem doctor``."""

import sys


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(
            "usage: python -m femdem doctor [--clear-cache]    (report versions and check each "
            "piece of the stack;\n"
            "       --clear-cache first deletes the compiled kernels, e.g. after editing femdem)"
        )
        return 0 if argv else 2
    if argv[0] == "doctor":
        from .doctor import main as doctor

        return doctor(argv[1:])
    print(f"femdem: unknown command '{argv[0]}'; try 'python -m femdem doctor'", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
