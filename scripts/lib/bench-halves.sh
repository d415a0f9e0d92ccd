# Sourced by the benchmark scripts that run a whole half of the many-dataset
# benchmark (docs/studies.md, "Benchmark"): which recordings a half holds.

# bench_half SCRIPT HALF: sets a, b and c to the half's three `gsr gen`
# seeds (tune 11-13, heldout 14-16, fresh 17-19: recordings made after the
# defaults were fixed on the held-out half); another half ends the script.
bench_half() {
  case "$2" in
    tune) a=11 b=12 c=13 ;;
    heldout) a=14 b=15 c=16 ;;
    fresh) a=17 b=18 c=19 ;;
    *) echo "$1: the half is tune, heldout or fresh, not '$2'" >&2; exit 2 ;;
  esac
}

# bench_recordings: calls the script's `one TASK SEED MIX [CEILING]` for
# each of the half's six recordings, one mix each: 50 worse + 10 better, 20
# + 20, and 50 + 10 with 20 failed attempts (pick-place) or worse + okay
# (the maze, whose operators never fail), the first five with their
# better-only ceiling.
bench_recordings() {
  one pick-place "$a" 50+10 0+10
  one maze "$a" 50+10 0+10
  one pick-place "$b" 20+20 0+20
  one maze "$b" 20+20 0+20
  one pick-place "$c" 50+10+20 0+10
  one maze "$c" worse_okay
}
