"""sequencer and deliberative_sequencer: declarative sequences of skills (see ad_arch.sequencing)."""

from ad_arch import Level, SkillKind, register
from ad_arch.sequencing import Sequencer


@register
class AutomaticSequencer(Sequencer):
    name = "sequencer"
    level = Level.AUTOMATIC
    kind = SkillKind.PERCEPTIVE


@register
class DeliberativeSequencer(Sequencer):
    """Activates deliberative skills one at a time; none run concurrently."""

    name = "deliberative_sequencer"
    level = Level.DELIBERATIVE
    kind = SkillKind.DELIBERATIVE
    one_deliberative_at_a_time = True
