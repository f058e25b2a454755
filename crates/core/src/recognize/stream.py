# The phones of 16 kHz mono S16LE speech streamed on stdin, by pocketsphinx's allphone
# search (decoder.py's) fed as it comes. Says "ready" once the model is loaded. Requests:
# one byte ("d" data, "e" end of utterance, "c" clear), a 4-byte little-endian length
# and that many bytes of samples (data only). After each
# request: the phones now settled, "start<TAB>end<TAB>PHONE" in seconds from the
# utterance's start, then a line ".". A phone is settled once LOOKAHEAD seconds of audio
# follow its end (the search's best path no longer changes there, as a rule), or at "e";
# what is heard is never held back longer than MOST seconds: a phone not settled by then
# (a long pause, a long vowel) is given in part, as the path has it then.
import struct

LOOKAHEAD = float(sys.argv[1])
MOST = float(sys.argv[2])
decoder = allphone_decoder()
frate = decoder.config["frate"]
behind = round(LOOKAHEAD * frate)
most_behind = round(MOST * frate)
# Frames: the least of a phone left once its start is settled that is shown.
SLIVER = 3
stdin, stdout = sys.stdin.buffer, sys.stdout
stdout.write("ready\n")
stdout.flush()
# Per utterance: whether it started, the samples fed, the frame its settled phones reach.
started, samples, settled = False, 0, 0


def settle(limit, most=None):
    """Writes the best path's phones ending by frame `limit` not yet written; then, if
    what is written ends before frame `most`, the path's phone there up to `most`."""
    global settled
    out = []
    segments = list(decoder.seg() or ())
    for s in segments:
        end = s.end_frame + 1
        if end <= settled:
            continue
        if end > limit:
            break
        if s.start_frame < settled and end - settled < SLIVER:
            # What is left of a phone whose start was settled with the one before: the
            # phone after it takes its place.
            continue
        # From where the last settled phone ended, so that none overlap and none are
        # apart, wherever the path now puts its boundary.
        out.append(f"{settled / frate:.3f}\t{end / frate:.3f}\t{s.word}\n")
        settled = end
    if most is not None and most > settled:
        # A long phone (a pause above all) is not held back for longer than MOST: its
        # part so far is given as the path has it now.
        here = next((s for s in segments if s.end_frame + 1 > settled), None)
        if here is not None:
            out.append(f"{settled / frate:.3f}\t{most / frate:.3f}\t{here.word}\n")
            settled = most
    stdout.write("".join(out))


while True:
    head = stdin.read(5)
    if len(head) < 5:
        break
    op, n = head[:1], struct.unpack("<I", head[1:])[0]
    data = stdin.read(n) if n else b""
    if op == b"d" and data:
        if not started:
            decoder.start_utt()
            started, samples, settled = True, 0, 0
        decoder.process_raw(data, full_utt=False)
        samples += len(data) // 2
        heard = samples * frate // 16000
        settle(heard - behind, heard - most_behind)
    elif op == b"e" and started:
        decoder.end_utt()
        settle(sys.maxsize)
        started = False
    elif op == b"c" and started:
        decoder.end_utt()
        started = False
    stdout.write(".\n")
    stdout.flush()
