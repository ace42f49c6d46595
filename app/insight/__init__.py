"""The inspector's insight views (issue 33): what the agent imagines, which steps an answer rests on, and the room
edited under the agent.

* :mod:`app.insight.room_copy`: a copy of a session's room as a snapshot saw it, on a worker thread of its own;
* :mod:`app.insight.imagination`: SimCore's predicted frames beside the copy's true ones, and their error;
* :mod:`app.insight.attribution`: the change in the probe's answer when one step's frame is blanked.

Editing the room itself happens on the session thread (:meth:`app.sessions.Session.edit`); the routes are
:mod:`app.routes.insight`.
"""
