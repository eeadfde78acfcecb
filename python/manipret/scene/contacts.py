"""The vocabulary of contacts between a body and furniture (DESIGN.md §1, §3.6).

A contact is a joint within a documented distance of a part's surface. Its *kind* follows
from the joint and the part's role; its *status* says what retargeting did with it:

- kind ``"manipulation"`` (hands on the task plane while manipulating), ``"support"`` (pelvis,
  thighs on a seat, feet on the floor, back on a backrest), ``"auxiliary"`` (an elbow on the
  desk, …);
- status ``"kept"`` (an IK target in the target scene), ``"sacrificed"`` (given up: no
  counterpart, or out of reach of the reference pose), ``"ignored"`` (auxiliary contacts).

The types are ``Literal`` string types, so reports and JSON keep the plain strings and a type
checker catches a misspelt kind or status.
"""

from __future__ import annotations

from typing import Literal, get_args

__all__ = ["ContactKind", "ContactStatus", "CONTACT_KINDS", "CONTACT_STATUSES"]

#: What a contact is for (see the module docstring).
ContactKind = Literal["manipulation", "support", "auxiliary"]
#: What retargeting did with a contact.
ContactStatus = Literal["kept", "sacrificed", "ignored"]

#: Every kind, in priority order (manipulation first).
CONTACT_KINDS: tuple[ContactKind, ...] = get_args(ContactKind)
#: Every status.
CONTACT_STATUSES: tuple[ContactStatus, ...] = get_args(ContactStatus)
