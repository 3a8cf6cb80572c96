// robocrane: the winch profile generator's ruckig call without Python in between.
//
// One six-DOF ruckig generator (static DOFs) bound at creation to the controller's
// target arrays and set-point state; rc_update runs one cycle of
// robocrane.control.profiles.WinchProfiles: phase synchronisation, and time
// synchronisation for this cycle when phase synchronisation rejects the input.
// Built by robocrane.control.ruckig_native against the installed ruckig's own
// sources; the tests check it against ruckig's Python binding bit for bit.

#include <ruckig/ruckig.hpp>

#include <cmath>
#include <new>

namespace {

constexpr int kAbiVersion = 1;

// results, as robocrane.control.profiles' PROFILE_OK, PROFILE_FINISHED, PROFILE_ERROR
constexpr int kOk = 0;
constexpr int kFinished = 1;
constexpr int kError = 2;

struct Generator {
    ruckig::Ruckig<6> otg;
    ruckig::InputParameter<6> inp;
    ruckig::OutputParameter<6> out;
    const double* target_position;  // [6]
    const double* target_velocity;  // [6]
    double* state;  // position [0, 6), velocity [6, 12), acceleration [12, 18), calculation [µs] [18]

    explicit Generator(double dt) : otg(dt) {}
};

bool accepted(ruckig::Result r) {
    return r == ruckig::Result::Working || r == ruckig::Result::Finished;
}

}  // namespace

#define RC_API extern "C" __attribute__((visibility("default")))

RC_API int rc_abi_version() noexcept { return kAbiVersion; }

// limits: cable speed, acceleration, jerk (the same for the six winches)
RC_API void* rc_create(double dt, const double* limits, const double* target_position,
                       const double* target_velocity, double* state) noexcept {
    if (!(dt > 0.0) || !std::isfinite(dt)) {
        return nullptr;
    }
    Generator* g = new (std::nothrow) Generator(dt);
    if (g == nullptr) {
        return nullptr;
    }
    for (int i = 0; i < 6; ++i) {
        g->inp.max_velocity[i] = limits[0];
        g->inp.max_acceleration[i] = limits[1];
        g->inp.max_jerk[i] = limits[2];
    }
    g->inp.synchronization = ruckig::Synchronization::Phase;
    g->target_position = target_position;
    g->target_velocity = target_velocity;
    g->state = state;
    return g;
}

RC_API void rc_destroy(void* handle) noexcept { delete static_cast<Generator*>(handle); }

// at rest at the state's position
RC_API void rc_reset(void* handle) noexcept {
    Generator* g = static_cast<Generator*>(handle);
    for (int i = 0; i < 6; ++i) {
        g->inp.current_position[i] = g->state[i];
        g->inp.current_velocity[i] = 0.0;
        g->inp.current_acceleration[i] = 0.0;
        g->state[6 + i] = 0.0;
        g->state[12 + i] = 0.0;
    }
}

// one cycle towards the bound targets; the state holds on an error
RC_API int rc_update(void* handle) noexcept {
    Generator* g = static_cast<Generator*>(handle);
    ruckig::InputParameter<6>& inp = g->inp;
    for (int i = 0; i < 6; ++i) {
        inp.target_position[i] = g->target_position[i];
        inp.target_velocity[i] = g->target_velocity[i];
    }
    ruckig::Result r;
    try {
        r = g->otg.update(inp, g->out);
        if (!accepted(r)) {
            inp.synchronization = ruckig::Synchronization::Time;
            r = g->otg.update(inp, g->out);
            inp.synchronization = ruckig::Synchronization::Phase;
        }
    } catch (...) {
        inp.synchronization = ruckig::Synchronization::Phase;
        return kError;
    }
    if (!accepted(r)) {
        return kError;
    }
    const ruckig::OutputParameter<6>& out = g->out;
    double* s = g->state;
    for (int i = 0; i < 6; ++i) {
        s[i] = out.new_position[i];
        s[6 + i] = out.new_velocity[i];
        s[12 + i] = out.new_acceleration[i];
    }
    s[18] = out.calculation_duration;
    out.pass_to_input(inp);
    return r == ruckig::Result::Finished ? kFinished : kOk;
}
