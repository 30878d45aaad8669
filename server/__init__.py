"""server."""

if __name__ != "hide.server":  # one name per module: never a second copy under the folder's name
    raise ImportError(f"this is the package 'hide.server', imported here as {__name__!r} (the folder's name, "
                      "from a checkout on sys.path); import hide.server instead (docs/architecture.md)")
