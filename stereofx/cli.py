"""Root of the ``stereofx`` command: a table of subcommands, each loaded only when used.

Each package owns its subcommands: a subcommand module defines ``add_arguments(parser)``
and ``run(args)``. Nothing here imports them until the subcommand is chosen, so
``stereofx depth`` never imports Mitsuba or a web framework. User errors
(:class:`reference.errors.StereofxError`) become one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from reference.errors import StereofxError

# name -> (module, one-line help). Keep this table the only place a subcommand is named.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "depth": ("reference.cli.depth", "disparity from a stereo pair (calibrated or not)"),
    "refine": ("reference.cli.refine", "refine a disparity map with a named strategy"),
    "fog": ("reference.cli.fog", "depth-aware fog"),
    "bokeh": ("reference.cli.bokeh", "depth-aware bokeh (lens blur)"),
    "star": ("reference.cli.star", "diffraction stars on highlights"),
    "synth": ("synth.cli", "render synthetic stereo scenes with ground truth (Mitsuba 3)"),
    "bench": ("evaluation.cli", "benchmark refinement strategies and effects; the main job"),
    "study": ("study.cli", "2AFC perceptual studies: stimuli, serve, analyze"),
    "edit": ("editor.cli", "interactive effect editor in the browser"),
}


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (``stereofx fog: error: …``) plus a ``--help`` hint,
    not the whole usage: the same shape as every other error of the command line."""

    def error(self, message):
        message = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


# Commands that read images through reference.io (they get --max-pixels).
_IMAGE_COMMANDS = {"depth", "refine", "fog", "bokeh", "star", "edit"}


def _pixel_count(text: str) -> int:
    try:
        v = float(text.replace("_", ""))  # 5e7 and 50_000_000 read as counts too
    except ValueError:
        v = float("nan")
    if not (v.is_integer() and v >= 1):
        raise argparse.ArgumentTypeError(f"must be a whole pixel count ≥ 1, got {text!r}")
    return int(v)


def _top_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="stereofx",
        description="Depth-aware photo effects from stereo pairs, with ground truth to test them.",
        epilog="Run 'stereofx COMMAND --help' for a command's options.",
    )
    p.add_argument("--version", action="version", version="stereofx 0.1.0")
    p.add_argument("command", nargs="?", choices=sorted(SUBCOMMANDS), metavar="COMMAND",
                   help="one of: " + ", ".join(f"{k} ({v[1]})" for k, v in SUBCOMMANDS.items()))
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = _top_parser()
    if not argv or argv[0].startswith("-"):
        top.parse_args(argv)  # handles --help / --version, errors otherwise
        top.print_help()
        return 2
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        top.error(f"unknown command {name!r}; choose from {', '.join(sorted(SUBCOMMANDS))}")
    module_name, help_text = SUBCOMMANDS[name]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            print(f"stereofx {name}: error: this command is not available yet ({module_name} missing)", file=sys.stderr)
            return 2
        raise
    parser = OneLineParser(prog=f"stereofx {name}", description=(module.__doc__ or help_text).strip().split("\n\n")[0])
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    if name in _IMAGE_COMMANDS:
        from reference.validation import DEFAULT_MAX_PIXELS

        parser.add_argument("--max-pixels", type=_pixel_count, default=None, metavar="N",
                            help="largest image (width × height) read, checked from the file's header before "
                                 f"decoding (default {DEFAULT_MAX_PIXELS:,}); raise it for bigger photos if the "
                                 "machine has the memory")
        parser.add_argument("--max-memory", default=None, metavar="SIZE",
                            help="refuse (in one line, before allocating) work whose estimated peak would take "
                                 "the process above SIZE, e.g. 2G or 800M (default: the machine's available memory)")
    module.add_arguments(parser)
    args = parser.parse_args(rest)
    if args.quiet:
        from reference.progress import set_quiet

        set_quiet(True)
    if getattr(args, "max_pixels", None) is not None:
        from reference.io import set_max_pixels

        set_max_pixels(args.max_pixels)
    try:
        from reference import memory

        with memory.limit(getattr(args, "max_memory", None)):
            code = module.run(args)
    except StereofxError as exc:
        print(f"stereofx {name}: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:  # a step the guard (reference.memory) does not estimate yet
        print(f"stereofx {name}: error: out of memory; try a smaller input (--scale 0.5 for matching)",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"stereofx {name}: interrupted", file=sys.stderr)
        return 130
    return int(code or 0)


if __name__ == "__main__":
    raise SystemExit(main())
