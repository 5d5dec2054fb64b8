"""The ``anyview`` command line: a thin layer over library functions.

Sub-commands come from the ``anyview.commands`` entry-point group: each package (rigtools,
calib, adapter) registers its own, so this shared package never imports the others. A command
handler returns an exit status; bad input raises ``InputError`` and exits 2 with one line.
"""

from __future__ import annotations

import argparse
import multiprocessing
import signal
import sys
import threading
from importlib.metadata import entry_points
from typing import Callable

from .errors import InputError


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose usage errors are one line (exit 2) instead of usage + error."""

    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


class CommandLine:
    """Registry handed to each package's ``register`` function."""

    def __init__(self):
        self.parser = _Parser(prog="anyview", description="Calibrate a Franka camera rig and adapt a "
                              "geometry-aware reward model to it.",
                              formatter_class=argparse.RawDescriptionHelpFormatter)
        self._top = self.parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
        self._groups: dict[str, argparse._SubParsersAction] = {}

    def group(self, name: str, help: str):
        """Sub-parsers of a command group (``rig``, ``calib``, ...), created on first use."""
        if name not in self._groups:
            p = self._top.add_parser(name, help=help, description=help)
            self._groups[name] = p.add_subparsers(dest="subcommand", metavar="SUBCOMMAND", parser_class=_Parser)
            p.set_defaults(_group_parser=p)
        return self._groups[name]

    def command(self, name: str, *, help: str, example: str, handler: Callable[[argparse.Namespace], int],
                group: str | None = None, group_help: str = "") -> argparse.ArgumentParser:
        """Add a command; returns its parser for arguments. ``example`` goes into --help."""
        parent = self._top if group is None else self.group(group, group_help)
        # ``help`` is %-formatted in the group's listing, the description is printed as written
        p = parent.add_parser(name, help=help, description=help.replace("%%", "%"), epilog=f"example:\n  {example}",
                              formatter_class=argparse.RawDescriptionHelpFormatter)
        p.set_defaults(_handler=handler)
        return p


class _Terminated(BaseException):
    """SIGTERM as an exception, so ``with`` blocks (worker pools, staged folders) clean up."""


_DEPTH = 0  # nesting of main() (the demo runs commands through it): only the outermost one reports


def _raise_terminated(signum, frame):
    # one termination is enough: a second SIGTERM (e.g. to the whole process group) while the
    # first one's clean-up runs would interrupt the clean-up itself
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise _Terminated()


def _unraisable(hook_args):
    """An interrupt raised inside a destructor or a C callback is printed and dropped by Python
    (a traceback, and the command runs on): deliver it to the main thread once more instead."""
    exc = hook_args.exc_value
    if isinstance(exc, (_Terminated, KeyboardInterrupt)):
        signum = signal.SIGTERM if isinstance(exc, _Terminated) else signal.SIGINT
        if signum == signal.SIGTERM:
            signal.signal(signal.SIGTERM, _raise_terminated)
        threading.Timer(0.05, signal.pthread_kill, (threading.main_thread().ident, signum)).start()
        return
    sys.__unraisablehook__(hook_args)


def _close_progress_bars() -> None:
    """Close the progress bars an interrupted command left open, so that they are not redrawn after
    (below) the one-line message when the interpreter collects them."""
    tqdm_module = sys.modules.get("tqdm.std")
    for bar in list(getattr(getattr(tqdm_module, "tqdm", None), "_instances", None) or ()):
        try:
            bar.close()
        except Exception:  # noqa: BLE001 - a bar that cannot redraw is closed well enough
            pass


def build_parser() -> argparse.ArgumentParser:
    cli = CommandLine()
    for ep in sorted(entry_points(group="anyview.commands"), key=lambda e: e.name):
        ep.load()(cli)
    return cli.parser


def main(argv: list[str] | None = None) -> int:
    global _DEPTH
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "_handler", None)
    if handler is None:
        (getattr(args, "_group_parser", None) or parser).print_help()
        return 2
    # A command run inside a multiprocessing worker (the demo's calibration pool) is not outermost
    # either: its SIGTERM must keep the default, or the pool's terminate() would turn into exit code
    # 143 and the worker would carry on while the parent waits for it.
    outer = _DEPTH == 0 and multiprocessing.parent_process() is None
    previous = hook = None
    if outer and threading.current_thread() is threading.main_thread():
        # The default SIGTERM kills this process alone and would orphan worker processes.
        previous = signal.signal(signal.SIGTERM, _raise_terminated)
        hook, sys.unraisablehook = sys.unraisablehook, _unraisable
    _DEPTH += 1
    try:
        return int(handler(args) or 0)
    except InputError as exc:
        print(f"anyview: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, PermissionError, IsADirectoryError, NotADirectoryError) as exc:
        print(f"anyview: error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if not outer:
            raise  # a command run by another (the demo): the outermost one reports it
        _close_progress_bars()
        print("anyview: interrupted", file=sys.stderr)
        return 130
    except _Terminated:
        if not outer:
            raise
        _close_progress_bars()
        print("anyview: terminated", file=sys.stderr)
        return 143
    finally:
        _DEPTH -= 1
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if hook is not None:
            sys.unraisablehook = hook


if __name__ == "__main__":
    sys.exit(main())
