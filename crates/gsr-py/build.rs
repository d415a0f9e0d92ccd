//! Records the git commit this binary is built from (`gsr_build_info`).
fn main() {
    gsr_build_info::emit();
}
