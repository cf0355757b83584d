"""Hook specifications: every hook ns1002 calls, in the order a run calls them.

Plugins implement hooks with the marker ``from ns1002_core import hookimpl`` and are found
through the entry point group ``ns1002.hooks`` (a module or object with hookimpls), or by
``Registry.pm.register(obj)`` in-process. Components (instruments, sources, filters,
presenters, calibrations) are not hooks: they are classes found through the groups
``ns1002.<kind>``; hooks let a plugin react to and extend what the core does with them.
The simulator's sensor models are not hooks either: a driver ships its own as
``Instrument.sensor_model`` (:class:`~ns1002_core.interfaces.SensorModel`), which the
simulator reads from the registered class.

Every hook is called with keyword arguments; an implementation may accept only the
arguments it uses. New arguments may be added to a hook, none removed or renamed.
Set ``NS1002_TRACE_HOOKS=1`` to log every hook call.
"""

from __future__ import annotations

import pluggy

hookspec = pluggy.HookspecMarker("ns1002")
hookimpl = pluggy.HookimplMarker("ns1002")


# --- start-up ------------------------------------------------------------------------------

@hookspec
def ns1002_register(registry):
    """Called once, when a :class:`~ns1002_core.registry.Registry` first discovers plugins.

    registry : the Registry; call ``registry.register(cls, kind=..., name=...)`` to add
        components that are not published as entry points (e.g. generated ones).
    Returns nothing.
    """


@hookspec
def ns1002_add_commands(subparsers):
    """Called when the ``ns1002`` command line is built, before arguments are parsed.

    subparsers : the ``argparse`` sub-parser action; add commands with
        ``subparsers.add_parser(name, help=...)`` and set ``func=callable(args) -> int``
        with ``parser.set_defaults(func=...)``; the callable returns the exit code.
    Returns nothing.
    """


@hookspec
def ns1002_spec_sections():
    """Called when a spec is validated, to learn the top-level tables plugins read.

    Returns a dict ``{table name: attrs options class}`` (see :mod:`ns1002_core.options`);
    the table is then accepted in a spec and checked with the rest of it, every problem
    with its line (the live room declares ``[live]`` this way). Built-in tables
    (``session``, ``site``, ``instruments``, ...) cannot be redeclared.
    """


# --- a run ---------------------------------------------------------------------------------

@hookspec
def ns1002_run_started(spec, session_path):
    """Called when a pipeline run has loaded its spec and opened its session.

    spec : the validated :class:`~ns1002_core.spec.Spec`
    session_path : :class:`pathlib.Path` of the session file (None when live without a file)
    Returns nothing.
    """


@hookspec
def ns1002_records_decoded(instrument, stream, records):
    """Called after records of one stream have been decoded and put on the session clock,
    once per stream in a batch run and once per batch while recording live.

    instrument : the instrument's name in the spec
    stream : the stream's name
    records : dict of numpy arrays (columns), with ``t_s`` (session time, s); read only
    Returns nothing.
    """


@hookspec
def ns1002_track_computed(name, track):
    """Called when a position source has produced its track.

    name : the source's name in the spec; track : the :class:`~ns1002_core.track.Track`
    Returns nothing.
    """


@hookspec
def ns1002_fused(name, result):
    """Called when a filter has produced its result.

    name : the filter's name in the spec; result : :class:`~ns1002_core.track.FusedResult`
    (under ``ns1002 run`` extras the filter spilled are columns read from the results file)
    Returns nothing.
    """


@hookspec
def ns1002_run_finished(result):
    """Called when a run has stored everything and the presenters are done.

    result : the :class:`~ns1002_core.pipeline.RunResult`
    Returns nothing.
    """
