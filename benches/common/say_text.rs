//! The text `say`'s bench speaks, about 68 seconds read aloud: shared with the morph
//! bench, which renders its frames.

pub const TEXT: &str = "The quick brown fox jumps over the lazy dog near the bank of the river. \
    A talking face is a collection of viseme images and the flows between them. \
    Morphing along these flows gives smooth transitions from one mouth shape to the next. \
    Festival tells us which phones are spoken and when, so the lips move with the voice. \
    Each frame is a morph between two visemes at a point set by the time of the frame. \
    The frames and the audio go through GStreamer into an MP4 file that any player opens. \
    This sentence is here to make the text last about a minute when it is read aloud. \
    So is this one, which talks about nothing in particular for a little while longer. \
    Mama made a pie for Bob, and Bob ate the pie before anybody else could have a bite. \
    Peter Piper picked a peck of pickled peppers, or so the old rhyme tells us anyway. \
    She sells sea shells by the sea shore, and the shells she sells are surely sea shells. \
    How much wood would a woodchuck chuck if a woodchuck could chuck wood all day long?";
