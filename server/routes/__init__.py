"""The API's routers, one per concern: planning, acting, registry, health + viewer.

Each router gets the shared :class:`hide.server.state.ServerState` through the ``State`` dependency;
``hide.server.app.create_app`` includes them (a new concern, such as ``/v1/compat``, is one more module here
and one ``include_router`` line there).
"""
