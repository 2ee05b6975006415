"""Command line of compiled.py: build one model (the background build process) or precompile the
models of every scenario of a configuration directory (scripts/setup.sh).

    python -m posture_generator.core.build_models precompile <config_dir>
    python -m posture_generator.core.build_models build <spec.json> <target_dir> <cc>
"""
import sys

from .compiled import build_into_cache, precompile


def main(argv) -> int:
    if argv[:1] == ["precompile"] and len(argv) == 2:
        return precompile(argv[1])
    if argv[:1] == ["build"] and len(argv) == 4:
        return build_into_cache(*argv[1:])
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
