# The phones of 16 kHz mono s16le speech on stdin, by the allphone search of decoder.py:
# one "start<TAB>end<TAB>PHONE" line each on stdout, in seconds.

raw = sys.stdin.buffer.read()
if not raw:
    sys.exit(0)
decoder = allphone_decoder()
decoder.start_utt()
decoder.process_raw(raw, full_utt=True)
decoder.end_utt()
frate = decoder.config["frate"]
lines = [
    f"{s.start_frame / frate:.3f}\t{(s.end_frame + 1) / frate:.3f}\t{s.word}\n"
    for s in decoder.seg()
]
sys.stdout.write("".join(lines))
