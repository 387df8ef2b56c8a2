"""URDF handling: untrusted files checked before Pinocchio parses them, summaries, edits.

* :mod:`.safety` -- reading an untrusted URDF (size, depth, entities, meshes, inertias);
* :mod:`.chain` -- the kinematic chain: the tip, each link's next joint and length;
* :mod:`.summary` -- what a URDF describes (yourdfpy), as data and as text;
* :mod:`.edit` -- edits of link masses and lengths.

The arm itself (:mod:`flexarm.arm`) loads a checked URDF into Pinocchio. The URDF files
flexarm ships live in the top-level ``urdf/`` folder of the source tree, reached as
``flexarm/urdf/files`` (:func:`flexarm.load.shipped_urdf`).
"""
