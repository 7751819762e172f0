"""Every error ad_arch raises, in one place.

Each message says what was wrong and what to do about it.

    ADError
    ├── ConfigError            bad zenoh options or environment variables
    ├── SchemaError            a payload that does not decode or validate
    ├── KeyLayoutError         a name that cannot be part of a key expression
    ├── SkillNotFound          no live skill with that name (with suggestions)
    ├── ActivationRefused      the skill answered no, with its reason
    ├── SkillContractError     a skill's declarations or returned values are wrong
    ├── SkillAlreadyRunning    a second process with the same skill name
    ├── RequestTimeout         no answer within the timeout
    └── RemoteError            the remote side replied with an error
"""

from __future__ import annotations


class ADError(Exception):
    """Base of every ad_arch error."""
