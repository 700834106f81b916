"""The front ends and what they share, in layers; a module imports only the layers below it.

    config.py    scene files (TOML, JSON) read and written
    flags.py     the value types, the parser and every group of flags
    recipe.py    a scene's settings, validated, and the forest and scene they make
    jobs.py      a render job: frames and tiles as items, the in-process executor, assembly,
                 frame digests, the progress bar and the PoCL thread cap
    cluster.py   the Dask executor, and the choice of where a job runs
    animate.py   `forestcl animate`: shots, frame folders, videos      (a front end)
    gui.py       `forestcl gui`: the window's server                   (a front end)
    cli.py       the `forestcl` command: its parser, its own commands, and the entry point
                 that hands `animate` and `gui` to their front ends
"""
