// Every Ice call of duet's middleware boundary (see ice_link.hpp).
#include "ice/ice_link.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdio>
#include <cstring>
#include <limits>
#include <mutex>
#include <optional>
#include <thread>

#include <Ice/Ice.h>
#include <IceStorm/IceStorm.h>

#include <duet/time/spsc_queue.hpp>

#include "KinovaArm.h"        // slice2cpp, from examples/ice/slice
#include "VRControllerPub.h"  // slice2cpp, from examples/ice/slice
#include "ice/kinova_message.hpp"
#include "ice/vr_message.hpp"

namespace duet::ice {
namespace {

using namespace std::chrono_literals;

/// A line for the episode's log, handed between threads without locking.
struct Note {
  std::array<char, 240> text{};
};
template <std::size_t N>
void push_note(SpscQueue<Note, N>& queue, const std::string& text) noexcept {
  Note note;
  std::snprintf(note.text.data(), note.text.size(), "%s", text.c_str());
  (void)queue.try_push(note);  // a full queue drops the line, never blocks
}
template <std::size_t N>
void drain_notes(SpscQueue<Note, N>& queue, std::vector<std::string>& out) {
  Note note;
  while (queue.try_pop(note)) out.emplace_back(note.text.data());
}

/// One dispatch thread per communicator: each servant's calls come from one
/// thread, so a single-producer queue is enough.
Ice::InitializationData one_dispatch_thread() {
  Ice::InitializationData data;
  data.properties = Ice::createProperties();
  data.properties->setProperty("Ice.ThreadPool.Server.Size", "1");
  data.properties->setProperty("Ice.ThreadPool.Server.SizeMax", "1");
  data.properties->setProperty("Ice.Warn.Connections", "0");
  return data;
}

std::string describe(const std::exception& e) {
  std::string text = e.what();
  std::replace(text.begin(), text.end(), '\n', ' ');
  return text;
}

VrPose plain(const RoboCompVRControllerPub::Pose& p) {
  return {p.x, p.y, p.z, p.rx, p.ry, p.rz, p.qrx, p.qry, p.qrz, p.qrw};
}
VrController plain(const RoboCompVRControllerPub::Controller& c) {
  return {c.trigger, c.grab, c.x, c.y, c.thumbstickCapTouch, c.aButton, c.aButtonCapTouch, c.bButton,
          c.bButtonCapTouch};
}

std::string seconds_text(double t_s) {
  char text[32];
  std::snprintf(text, sizeof text, "%.6f", t_s);
  return text;
}

}  // namespace

// ---------------------------------------------------------------------------
// The operator source
// ---------------------------------------------------------------------------

struct IceOperatorSource::Impl {
  struct Received {
    clock::time_point at{};
    teleop::TimedSample sample{};
    Note refusal{};  ///< why the message was refused (empty: it was not); logged when handed out
  };

  RoboCompConfig config;
  Ice::ObjectAdapterPtr adapter;
  std::shared_ptr<IceStorm::TopicPrx> topic;
  std::shared_ptr<Ice::ObjectPrx> subscriber;
  std::shared_ptr<RoboCompVRControllerPub::VRControllerPubPrx> publisher;

  SpscQueue<Received, 2048> queue;  // the dispatch thread → the loop
  SpscQueue<Note, 256> notes;       // the dispatch thread → the loop
  std::vector<std::string> loop_notes;  // the loop's own
  bool dropped_noted = false;                // dispatch thread only
  VrController controllers[2];               // dispatch thread only: the latest sendControllers
  std::optional<clock::time_point> controllers_at;  // dispatch thread only: when they came
  bool controllers_stale_noted = false;      // dispatch thread only

  // The loop's side.
  std::optional<Received> pending;  // popped, not yet due
  clock::time_point start{};
  bool started = false;
  double last_arrival_s = -1.0;
  double last_stamp_s = -std::numeric_limits<double>::infinity();
  bool gap_noted = false;
  double last_haptic_s = -std::numeric_limits<double>::infinity();
  float last_intensity[2] = {0.0f, 0.0f};
  bool haptic_failure_noted = false;
  std::atomic<bool> haptic_failed{false};    // set by Ice's callback thread
  double haptics_again_s = 0.0;              // after a failure, no publishing before this
  bool coalesce_noted = false;

  // Last, so destroyed first: no dispatch thread runs once the members go.
  Ice::CommunicatorHolder communicator;

  void on_poses(clock::time_point at, const VrPose& head, const VrPose& left, const VrPose& right) noexcept {
    Received r;
    r.at = at;
    auto sample = to_operator_sample(head, left, right, controllers[0], controllers[1], config.mapping);
    // Grips last read long ago are no reading of the grips: a fault, both arms stop.
    const bool stale = !controllers_at || at - *controllers_at > std::chrono::duration<double, std::milli>(
                                                                      config.controller_timeout_ms);
    if (sample && stale && controllers_at) {
      sample->left.grip = sample->right.grip = std::numeric_limits<double>::quiet_NaN();
      if (!controllers_stale_noted) push_note(notes, "no sendControllers for the last " +
                                                         std::to_string(static_cast<int>(config.controller_timeout_ms)) +
                                                         " ms: the grips are unknown, the arms stop");
      controllers_stale_noted = true;
    } else if (!stale) {
      controllers_stale_noted = false;
    }
    if (sample) {
      r.sample.sample = *sample;
    } else {
      r.sample.sample = refused_sample();  // the controller stops both arms on it
      std::snprintf(r.refusal.text.data(), r.refusal.text.size(), "refused sendPoses: %s",
                    sample.error().text().c_str());
    }
    if (!queue.try_push(r) && !dropped_noted) {
      dropped_noted = true;
      push_note(notes, "the loop fell behind: samples dropped");
    }
  }
  void on_controllers(clock::time_point at, const VrController& left, const VrController& right) noexcept {
    controllers[0] = left;  // applied with the next poses (≤ one frame later)
    controllers[1] = right;
    controllers_at = at;
  }
};

namespace {

class VrSubscriber final : public RoboCompVRControllerPub::VRControllerPub {
 public:
  explicit VrSubscriber(IceOperatorSource::Impl& impl) : impl_(&impl) {}
  void sendControllers(RoboCompVRControllerPub::Controller left, RoboCompVRControllerPub::Controller right,
                       const Ice::Current&) override {
    impl_->on_controllers(clock::now(), plain(left), plain(right));
  }
  // duet's own haptics come back on the topic it subscribes to: not for it.
  void sendHaptics(RoboCompVRControllerPub::Haptic, RoboCompVRControllerPub::Haptic, const Ice::Current&) override {}
  void sendPoses(RoboCompVRControllerPub::Pose head, RoboCompVRControllerPub::Pose left,
                 RoboCompVRControllerPub::Pose right, const Ice::Current&) override {
    impl_->on_poses(clock::now(), plain(head), plain(left), plain(right));
  }

 private:
  IceOperatorSource::Impl* impl_;
};

/// The topic, created if nobody has yet.
std::shared_ptr<IceStorm::TopicPrx> retrieve_or_create(const std::shared_ptr<IceStorm::TopicManagerPrx>& manager,
                                                       const std::string& name) {
  try {
    return manager->retrieve(name);
  } catch (const IceStorm::NoSuchTopic&) {
    try {
      return manager->create(name);
    } catch (const IceStorm::TopicExists&) {
      return manager->retrieve(name);  // created in between by another component
    }
  }
}

}  // namespace

IceOperatorSource::IceOperatorSource(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

std::expected<std::unique_ptr<IceOperatorSource>, std::string> IceOperatorSource::subscribe(
    const RoboCompConfig& config) {
  auto impl = std::make_unique<Impl>();
  impl->config = config;
  std::string step = "starting Ice";
  try {
    impl->communicator = Ice::initialize(one_dispatch_thread());
    const Ice::CommunicatorPtr& ic = impl->communicator.communicator();
    step = "the TopicManager at '" + config.topic_manager + "'";
    auto manager = Ice::checkedCast<IceStorm::TopicManagerPrx>(
        ic->stringToProxy(config.topic_manager)->ice_invocationTimeout(2000));
    if (!manager) return std::unexpected(step + ": not a TopicManager");
    step = "the topic '" + config.vr_topic + "'";
    impl->topic = retrieve_or_create(manager, config.vr_topic);
    step = "the subscriber's endpoints '" + config.subscriber_endpoints + "'";
    impl->adapter = ic->createObjectAdapterWithEndpoints("DuetVRSubscriber", config.subscriber_endpoints);
    impl->subscriber = impl->adapter->addWithUUID(std::make_shared<VrSubscriber>(*impl))->ice_oneway();
    impl->adapter->activate();
    step = "subscribing to '" + config.vr_topic + "'";
    impl->topic->subscribeAndGetPublisher(IceStorm::QoS{}, impl->subscriber);
    step = "the topic's publisher";
    impl->publisher = Ice::uncheckedCast<RoboCompVRControllerPub::VRControllerPubPrx>(
        impl->topic->getPublisher()->ice_oneway());
  } catch (const std::exception& e) {
    return std::unexpected("VR front-end over Ice: " + step + ": " + describe(e));
  }
  return std::unique_ptr<IceOperatorSource>(new IceOperatorSource(std::move(impl)));
}

IceOperatorSource::~IceOperatorSource() {
  try {
    if (impl_->topic && impl_->subscriber) impl_->topic->ice_invocationTimeout(1000)->unsubscribe(impl_->subscriber);
  } catch (const std::exception&) {
    // IceStorm gone first: nothing to undo.
  }
}

void IceOperatorSource::start(clock::time_point episode_start) {
  impl_->start = episode_start;
  impl_->started = true;
}

void IceOperatorSource::poll(double t_s, std::vector<teleop::TimedSample>& arrived) {
  Impl& p = *impl_;
  // Only what arrived by `t_s`: the loop's time may trail the wall clock a
  // little, and a sample from its future would read as a stale heartbeat.
  for (;;) {
    if (!p.pending && !p.queue.try_pop(p.pending.emplace())) {
      p.pending.reset();
      break;
    }
    Impl::Received& r = *p.pending;
    if (!p.started || r.at < p.start) {  // before the episode
      p.pending.reset();
      continue;
    }
    const double at_s = std::chrono::duration<double>(r.at - p.start).count();
    if (at_s > t_s) break;
    // Stamped on receipt (the wire has no time), but never closer to the
    // last stamp than `min_stamp_spacing_ms`: two frames that the network
    // delivers together would otherwise read as an impossible speed. A
    // frame that would be stamped more than that spacing after its arrival
    // comes faster than the spacing allows: it is dropped (the next frame
    // carries the same operator), so stamps never run ahead of arrival.
    const double spacing_s = 1e-3 * p.config.min_stamp_spacing_ms;
    const double stamp_s = std::max(at_s, p.last_stamp_s + spacing_s);
    if (stamp_s > at_s + spacing_s && r.refusal.text[0] == '\0') {
      if (!p.coalesce_noted) p.loop_notes.push_back("frames closer than min_stamp_spacing_ms: some dropped");
      p.coalesce_noted = true;
      p.pending.reset();
      continue;
    }
    r.sample.arrival_s = at_s;
    r.sample.stamp_s = stamp_s;
    p.last_stamp_s = r.sample.stamp_s;
    if (p.last_arrival_s < 0.0) p.loop_notes.push_back("stream: first message at t=" + seconds_text(at_s) + " s");
    if (p.gap_noted) p.loop_notes.push_back("stream: resumed at t=" + seconds_text(at_s) + " s");
    p.gap_noted = false;
    p.last_arrival_s = at_s;
    if (r.refusal.text[0] != '\0') p.loop_notes.emplace_back(r.refusal.text.data());
    arrived.push_back(r.sample);
    p.pending.reset();
  }
  // A gap of half the usual heartbeat timeout: say when the stream stopped.
  if (p.last_arrival_s >= 0.0 && !p.gap_noted && t_s - p.last_arrival_s > 0.05) {
    p.gap_noted = true;
    p.loop_notes.push_back("stream: no message since t=" + seconds_text(p.last_arrival_s) + " s");
  }
}

void IceOperatorSource::feedback(double t_s, const teleop::OperatorFeedback& fb) {
  OperatorSource::feedback(t_s, fb);
  Impl& p = *impl_;
  const VrHaptic left = to_vr_haptic(fb.haptic[0], p.config.haptic_frequency);
  const VrHaptic right = to_vr_haptic(fb.haptic[1], p.config.haptic_frequency);
  const bool edge = (left.intensity > 0.0f) != (p.last_intensity[0] > 0.0f) ||
                    (right.intensity > 0.0f) != (p.last_intensity[1] > 0.0f);
  const bool due = t_s - p.last_haptic_s >= 1.0 / p.config.haptic_rate_hz;
  if (p.haptic_failed.exchange(false)) {  // IceStorm gone: no reconnecting at 90 Hz
    p.haptics_again_s = t_s + 1e-3 * p.config.retry_after_ms;
    if (!p.haptic_failure_noted) p.loop_notes.push_back("sendHaptics failed: the topic is not reachable");
    p.haptic_failure_noted = true;
  }
  if ((!edge && !due) || t_s < p.haptics_again_s) return;
  p.last_haptic_s = t_s;
  p.last_intensity[0] = left.intensity;
  p.last_intensity[1] = right.intensity;
  try {
    // Oneway and asynchronous: the loop never waits on the network.
    std::atomic<bool>* failed = &p.haptic_failed;
    p.publisher->sendHapticsAsync(RoboCompVRControllerPub::Haptic{left.intensity, left.frequency},
                                  RoboCompVRControllerPub::Haptic{right.intensity, right.frequency}, nullptr,
                                  [failed](std::exception_ptr) { failed->store(true); });
  } catch (const std::exception& e) {
    if (!p.haptic_failure_noted) p.loop_notes.push_back("sendHaptics failed: " + describe(e));
    p.haptic_failure_noted = true;
  }
}

void IceOperatorSource::take_notes(std::vector<std::string>& notes) {
  drain_notes(impl_->notes, notes);
  for (std::string& n : impl_->loop_notes) notes.push_back(std::move(n));
  impl_->loop_notes.clear();
}

// ---------------------------------------------------------------------------
// The front-end's publisher
// ---------------------------------------------------------------------------

struct FrontEndPublisher::Impl {
  Ice::CommunicatorHolder communicator;
  std::shared_ptr<IceStorm::TopicPrx> topic;
  std::shared_ptr<RoboCompVRControllerPub::VRControllerPubPrx> publisher;
};

namespace {
RoboCompVRControllerPub::Pose wire(const VrPose& p) {
  return {p.x, p.y, p.z, p.rx, p.ry, p.rz, p.qrx, p.qry, p.qrz, p.qrw};
}
RoboCompVRControllerPub::Controller wire(const VrController& c) {
  return {c.trigger, c.grab, c.x, c.y, c.thumbstick_cap_touch, c.a_button, c.a_button_cap_touch, c.b_button,
          c.b_button_cap_touch};
}
}  // namespace

FrontEndPublisher::FrontEndPublisher(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
FrontEndPublisher::~FrontEndPublisher() = default;

std::expected<std::unique_ptr<FrontEndPublisher>, std::string> FrontEndPublisher::connect(
    const RoboCompConfig& config) {
  auto impl = std::make_unique<Impl>();
  try {
    impl->communicator = Ice::initialize();
    auto manager = Ice::checkedCast<IceStorm::TopicManagerPrx>(
        impl->communicator->stringToProxy(config.topic_manager)->ice_invocationTimeout(2000));
    if (!manager) return std::unexpected("front-end: '" + config.topic_manager + "' is not a TopicManager");
    impl->topic = retrieve_or_create(manager, config.vr_topic);
    impl->publisher = Ice::uncheckedCast<RoboCompVRControllerPub::VRControllerPubPrx>(
        impl->topic->getPublisher()->ice_oneway());
  } catch (const std::exception& e) {
    return std::unexpected("front-end: " + describe(e));
  }
  return std::unique_ptr<FrontEndPublisher>(new FrontEndPublisher(std::move(impl)));
}

void FrontEndPublisher::send_controllers(const VrController& left, const VrController& right) {
  impl_->publisher->sendControllers(wire(left), wire(right));
}
void FrontEndPublisher::send_poses(const VrPose& head, const VrPose& left, const VrPose& right) {
  impl_->publisher->sendPoses(wire(head), wire(left), wire(right));
}
bool FrontEndPublisher::wait_for_subscribers(std::size_t subscribers, std::chrono::milliseconds timeout) {
  const auto until = clock::now() + timeout;
  while (clock::now() < until) {
    if (impl_->topic->getSubscribers().size() >= subscribers) return true;
    std::this_thread::sleep_for(10ms);
  }
  return false;
}

// ---------------------------------------------------------------------------
// The arms' link
// ---------------------------------------------------------------------------

struct KinovaArmLink::Impl {
  struct Command {
    Vec7 qd[2] = {Vec7::Zero(), Vec7::Zero()};
    clock::time_point at{};
  };

  RoboCompConfig config;
  std::shared_ptr<RoboCompKinovaArm::KinovaArmPrx> arms[2];
  std::shared_ptr<RoboCompKinovaArm::KinovaArmPrx> arms_oneway[2];  // zeros to a faulted arm: never wait on it
  LatestValue<Command> command;              // the loop → the link
  LatestValue<DualJointState<7>> state;      // the link → the loop
  std::atomic<bool> gripper_closed[2] = {false, false};  // the loop's wish; the link makes it so
  SpscQueue<Note, 256> notes;                // the link → the loop
  std::atomic<bool> stop{false};
  std::thread thread;
  // Last, so destroyed first (after the thread has been joined).
  Ice::CommunicatorHolder communicator;

  void run();
  void send_zero_once() noexcept;
};

namespace {
constexpr const char* arm_names[2] = {"left", "right"};
}

void KinovaArmLink::Impl::run() {
  const auto ms = [](double v) {
    return std::chrono::duration_cast<clock::duration>(std::chrono::duration<double, std::milli>(v));
  };
  const auto period = ms(config.link_period_ms), stale_after = ms(config.command_stale_ms),
             retry_after = ms(config.retry_after_ms), frozen_after = ms(config.state_frozen_ms);
  Command latest;
  bool have_command = false, late_noted = false, zero_latched = false;
  clock::time_point last_period_at = clock::now();
  bool faulted[2] = {false, false};
  clock::time_point retry_at[2] = {}, zero_again_at[2] = {};
  // What the arm said last: its angles (readings are unwrapped against them)
  // and its timestamp, with when that last changed (a frozen state is a fault).
  std::optional<Vec7> previous_q[2];
  std::int64_t last_timestamp[2] = {0, 0};
  clock::time_point timestamp_changed_at[2] = {clock::now(), clock::now()};
  bool timestamps_unset_noted = false;
  // The grippers: what was last made so (a failed call is tried again).
  // Open is assumed at the start: a gripper moves only when commanded.
  std::optional<bool> gripper_sent[2] = {false, false};
  std::atomic<int> gripper_pending[2] = {0, 0};  // an asynchronous call in flight
  RoboCompKinovaArm::TJointSpeeds speeds, zero;
  speeds.jointSpeeds.resize(arm_joints);
  zero.jointSpeeds.assign(arm_joints, 0.0f);
  const auto send_zero_oneway = [&](int arm) {
    try {
      arms_oneway[arm]->moveJointsWithSpeedAsync(zero, nullptr, [](std::exception_ptr) {});
    } catch (const std::exception&) {
      // Not even queued: the arm's own watchdog stops it.
    }
  };
  clock::time_point next = clock::now();
  while (!stop.load(std::memory_order_acquire)) {
    next += period;
    if (clock::now() - next > 10 * period) next = clock::now();  // far behind: do not burst to catch up
    std::this_thread::sleep_until(next);
    Command c;
    if (command.read(c)) {
      latest = c;
      have_command = true;
    }
    const clock::time_point sent_at = clock::now();
    const bool fresh = have_command && sent_at - latest.at <= stale_after;
    if (have_command && !fresh && !late_noted) push_note(notes, "the controller's command is late: zero speeds sent");
    late_noted = have_command && !fresh;
    // Once zeroed for a late command the arms stay at zero, and no state is
    // handed on (the controller stops on the state's age), until the
    // controller itself commands zero: resuming its old speed would be a
    // step the arm was never braked into.
    // So does a stall of the link itself (the whole process stopped): the arm's
    // own watchdog may have stopped it meanwhile.
    if ((have_command && !fresh) || (have_command && sent_at - last_period_at > stale_after)) {
      if (!zero_latched && fresh) push_note(notes, "the link stalled: zero speeds until the controller commands zero");
      zero_latched = true;
    }
    last_period_at = sent_at;
    if (zero_latched && fresh && latest.qd[0].isZero(0.0) && latest.qd[1].isZero(0.0)) {
      zero_latched = false;
      push_note(notes, "the controller commands zero again: its commands go out");
    }
    const bool command_out = fresh && !zero_latched;

    for (int arm = 0; arm < 2; ++arm) {  // the grippers, asynchronously: a slow gripper never holds the arms up
      const bool wish = gripper_closed[arm].load(std::memory_order_relaxed);
      if (faulted[arm] || gripper_pending[arm].load() != 0 || gripper_sent[arm] == wish) continue;
      gripper_pending[arm] = 1;
      gripper_sent[arm] = wish;
      std::atomic<int>* pending = &gripper_pending[arm];
      const auto done = [pending] { pending->store(0); };
      const auto failed = [pending](std::exception_ptr) { pending->store(2); };
      try {
        if (wish) arms[arm]->closeGripperAsync([done](bool) { done(); }, failed);
        else arms[arm]->openGripperAsync(done, failed);
      } catch (const std::exception&) {
        pending->store(2);
      }
    }
    for (int arm = 0; arm < 2; ++arm)
      if (gripper_pending[arm].load() == 2) {  // failed: noted, and tried again next period
        push_note(notes, std::string(arm_names[arm]) + " arm: the gripper call failed; trying again");
        gripper_sent[arm].reset();
        gripper_pending[arm] = 0;
      }

    DualJointState<7> reading;
    reading.stamp = sent_at;  // the measurement is taken after the request left: never older than this
    bool complete = true;
    for (int arm = 0; arm < 2; ++arm) {
      if (faulted[arm] && sent_at < retry_at[arm]) {
        if (sent_at >= zero_again_at[arm]) {  // a faulted arm hears zero speeds, ten times a second
          send_zero_oneway(arm);
          zero_again_at[arm] = sent_at + std::chrono::milliseconds(100);
        }
        complete = false;
        continue;
      }
      const char* call = "moveJointsWithSpeed";
      try {
        to_wire_speeds(command_out && !faulted[arm] ? latest.qd[arm] : Vec7::Zero().eval(), speeds.jointSpeeds.data(),
                       config.units.speeds);
        arms[arm]->moveJointsWithSpeed(speeds);
        call = "getJointsState";
        const RoboCompKinovaArm::TJoints joints = arms[arm]->getJointsState();
        std::array<WireJoint, arm_joints> wire{};
        const std::size_t n = std::min(joints.joints.size(), wire.size());
        for (std::size_t j = 0; j < n; ++j)
          wire[j] = {joints.joints[j].id, joints.joints[j].angle, joints.joints[j].velocity};
        auto parsed = to_arm_reading(wire.data(), joints.joints.size(), config.units.angles,
                                     previous_q[arm] ? &*previous_q[arm] : nullptr);
        if (!parsed) throw std::runtime_error("refused reply: " + parsed.error().text());
        if (joints.timestamp == 0) {
          if (!timestamps_unset_noted)
            push_note(notes, std::string(arm_names[arm]) + " arm: TJoints.timestamp is 0: a frozen state cannot be told");
          timestamps_unset_noted = true;
        } else if (joints.timestamp != last_timestamp[arm]) {
          last_timestamp[arm] = joints.timestamp;
          timestamp_changed_at[arm] = clock::now();  // the reply's time: a stall of ours is not the arm's
        } else if (clock::now() - timestamp_changed_at[arm] > frozen_after) {
          throw std::runtime_error("refused reply: TJoints.timestamp has not changed for " +
                                   std::to_string(static_cast<int>(config.state_frozen_ms)) + " ms (a frozen state)");
        }
        previous_q[arm] = parsed->q_rad;
        (arm == 0 ? reading.q_left : reading.q_right) = parsed->q_rad;
        (arm == 0 ? reading.qd_left : reading.qd_right) = parsed->qd_rad_s;
        if (faulted[arm]) {
          // Back, but it was sent zeros only: the controller stopped on the
          // state's age and re-engages from rest; the next period sends its command.
          push_note(notes, std::string(arm_names[arm]) + " arm: the link is back");
          faulted[arm] = false;
          complete = false;
        }
      } catch (const std::exception& e) {
        if (!faulted[arm])
          push_note(notes, std::string(arm_names[arm]) + " arm: " + call + " failed: " + describe(e) +
                               "; zero speeds, no state until it answers (next attempt in " +
                               std::to_string(static_cast<int>(config.retry_after_ms)) + " ms)");
        faulted[arm] = true;
        send_zero_oneway(arm);  // at once: the arm must not keep its last speed
        zero_again_at[arm] = clock::now() + std::chrono::milliseconds(100);
        retry_at[arm] = clock::now() + retry_after;
        timestamp_changed_at[arm] = retry_at[arm];  // a fresh start for the frozen-state check
        complete = false;
      }
    }
    reading.gripper_left = gripper_closed[0].load() ? 1.0 : 0.0;  // not measured over Ice: the command
    reading.gripper_right = gripper_closed[1].load() ? 1.0 : 0.0;
    if (complete && !zero_latched) state.publish(reading);
  }
  send_zero_once();
  for (int arm = 0; arm < 2; ++arm)  // an asynchronous gripper call must not outlive its counter
    for (int i = 0; i < 200 && gripper_pending[arm].load() == 1; ++i) std::this_thread::sleep_for(5ms);
}

void KinovaArmLink::Impl::send_zero_once() noexcept {
  RoboCompKinovaArm::TJointSpeeds zero;
  zero.jointSpeeds.assign(arm_joints, 0.0f);
  for (auto& arm : arms) {
    try {
      arm->moveJointsWithSpeed(zero);
    } catch (const std::exception&) {
      // The arm is gone: its own watchdog stops it.
    }
  }
}

KinovaArmLink::KinovaArmLink(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

std::expected<std::unique_ptr<KinovaArmLink>, std::string> KinovaArmLink::open(const RoboCompConfig& config,
                                                                             const std::string& left_proxy,
                                                                             const std::string& right_proxy) {
  auto impl = std::make_unique<Impl>();
  impl->config = config;
  const std::string* proxies[2] = {&left_proxy, &right_proxy};
  int arm = -1;
  try {
    Ice::InitializationData data = one_dispatch_thread();
    // Connecting is bounded too: an arm that is gone costs a call timeout, not minutes.
    data.properties->setProperty("Ice.Override.ConnectTimeout",
                                 std::to_string(static_cast<int>(std::ceil(config.call_timeout_ms))));
    impl->communicator = Ice::initialize(data);
    for (arm = 0; arm < 2; ++arm) {
      auto proxy = impl->communicator->stringToProxy(*proxies[arm]);
      impl->arms[arm] = Ice::uncheckedCast<RoboCompKinovaArm::KinovaArmPrx>(
          proxy->ice_invocationTimeout(static_cast<int>(std::ceil(config.call_timeout_ms))));
      impl->arms_oneway[arm] = Ice::uncheckedCast<RoboCompKinovaArm::KinovaArmPrx>(proxy->ice_oneway());
    }
  } catch (const std::exception& e) {
    return std::unexpected(std::string("KinovaArm over Ice: ") +
                           (arm >= 0 ? std::string(arm_names[arm]) + " arm proxy '" + *proxies[arm] + "'" : "starting Ice") +
                           ": " + describe(e));
  }
  Impl* p = impl.get();
  impl->thread = std::thread([p] { p->run(); });
  return std::unique_ptr<KinovaArmLink>(new KinovaArmLink(std::move(impl)));
}

KinovaArmLink::~KinovaArmLink() {
  impl_->stop.store(true, std::memory_order_release);
  if (impl_->thread.joinable()) impl_->thread.join();
}

void KinovaArmLink::send(const Vec7& qd_left, const Vec7& qd_right) noexcept {
  Impl::Command c;
  c.qd[0] = qd_left;
  c.qd[1] = qd_right;
  c.at = clock::now();
  impl_->command.publish(c);
}

void KinovaArmLink::send_gripper(Side side, double closing) noexcept {
  impl_->gripper_closed[side == Side::left ? 0 : 1].store(closing > 0.5, std::memory_order_relaxed);
}

bool KinovaArmLink::read(DualJointState<7>& out) noexcept { return impl_->state.read(out); }
void KinovaArmLink::take_notes(std::vector<std::string>& notes) { drain_notes(impl_->notes, notes); }

// ---------------------------------------------------------------------------
// The served arms
// ---------------------------------------------------------------------------

struct KinovaArmServers::Impl {
  struct Arm {
    mutable std::mutex mutex;  // the simulator's side, never the controller's
    RoboCompKinovaArm::TJoints joints;
    Vec7 qd = Vec7::Zero();
    Vec7 max_speed = Vec7::Zero();
    clock::time_point last_command{};
    clock::time_point value_since{};  // when `qd` first arrived with its value
    bool have_command = false;
    bool timed_out = false;  // the simulator's side
    double gripper = 0.0;
  };
  RoboCompConfig config;
  Arm arms[2];
  std::mutex notes_mutex;
  std::vector<std::string> notes;
  std::atomic<std::uint64_t> served{0}, refused{0};
  // Last, so destroyed first: no servant runs once the arms go.
  Ice::CommunicatorHolder communicator;

  void note(std::string text) {
    const std::lock_guard lock(notes_mutex);
    if (notes.size() < 1000) notes.push_back(std::move(text));  // a flood of bad calls cannot fill memory
  }
};

namespace {

class ArmServant final : public RoboCompKinovaArm::KinovaArm {
 public:
  ArmServant(KinovaArmServers::Impl& impl, int arm) : impl_(&impl), arm_(arm) {}

  bool closeGripper(const Ice::Current&) override { return set_gripper(1.0); }
  void openGripper(const Ice::Current&) override { (void)set_gripper(0.0); }
  RoboCompKinovaArm::TGripper getGripperState(const Ice::Current&) override {
    const std::lock_guard lock(self().mutex);
    RoboCompKinovaArm::TGripper g{};
    g.opening = static_cast<float>(1.0 - self().gripper);
    return g;
  }
  RoboCompKinovaArm::TJoints getJointsState(const Ice::Current&) override {
    const std::lock_guard lock(self().mutex);
    return self().joints;
  }
  void moveJointsWithSpeed(RoboCompKinovaArm::TJointSpeeds speeds, const Ice::Current&) override {
    impl_->served.fetch_add(1, std::memory_order_relaxed);
    auto qd = from_wire_speeds(speeds.jointSpeeds.data(), speeds.jointSpeeds.size(), self().max_speed,
                               impl_->config.units.speeds);
    {
      const std::lock_guard lock(self().mutex);
      const Vec7 next = qd ? *qd : Vec7::Zero();  // refused: the arm stops
      self().last_command = clock::now();
      if (!self().have_command || next != self().qd) self().value_since = self().last_command;
      self().qd = next;
      self().have_command = true;
    }
    if (!qd) {
      impl_->refused.fetch_add(1, std::memory_order_relaxed);
      impl_->note(std::string(arm_names[arm_]) + " arm: refused moveJointsWithSpeed: " + qd.error().text() +
                  "; the arm stops");
    }
  }
  // Served arms move by speed only: anything else would bypass the limits of
  // whoever drives them. Refused, and the arm stops.
  void moveJointsWithAngle(RoboCompKinovaArm::TJointAngles, const Ice::Current&) override {
    stop_unsupported("moveJointsWithAngle");
  }
  void setCenterOfTool(RoboCompKinovaArm::TPose, RoboCompKinovaArm::ArmJoints, const Ice::Current&) override {
    stop_unsupported("setCenterOfTool");
  }
  RoboCompKinovaArm::TPose getCenterOfTool(RoboCompKinovaArm::ArmJoints, const Ice::Current&) override {
    RoboCompKinovaArm::TPose pose{};
    pose.qtd = 1.0f;
    pose.parent = "not served by duet (use duet's forward kinematics)";
    return pose;
  }
  RoboCompKinovaArm::TToolInfo getToolInfo(const Ice::Current&) override { return {}; }

 private:
  KinovaArmServers::Impl::Arm& self() const { return impl_->arms[arm_]; }
  bool set_gripper(double closing) {
    const std::lock_guard lock(self().mutex);
    self().gripper = closing;
    return true;
  }
  void stop_unsupported(const char* call) {
    {
      const std::lock_guard lock(self().mutex);
      self().qd.setZero();
      self().value_since = clock::now();
    }
    impl_->note(std::string(arm_names[arm_]) + " arm: " + call + " is not served; the arm stops");
  }

  KinovaArmServers::Impl* impl_;
  int arm_;
};

}  // namespace

KinovaArmServers::KinovaArmServers(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

std::expected<std::unique_ptr<KinovaArmServers>, std::string> KinovaArmServers::serve(const RoboCompConfig& config,
                                                                                   const Vec7& max_speed_left,
                                                                                   const Vec7& max_speed_right) {
  auto impl = std::make_unique<Impl>();
  impl->config = config;
  impl->arms[0].max_speed = max_speed_left;
  impl->arms[1].max_speed = max_speed_right;
  const std::string* endpoints[2] = {&config.left_arm_endpoints, &config.right_arm_endpoints};
  int arm = -1;
  try {
    impl->communicator = Ice::initialize(one_dispatch_thread());
    for (arm = 0; arm < 2; ++arm) {
      auto adapter = impl->communicator->createObjectAdapterWithEndpoints(
          std::string("DuetKinovaArm") + (arm == 0 ? "Left" : "Right"), *endpoints[arm]);
      adapter->add(std::make_shared<ArmServant>(*impl, arm), Ice::stringToIdentity(config.arm_identity));
      adapter->activate();
    }
  } catch (const std::exception& e) {
    return std::unexpected(std::string("serving the arms over Ice: ") +
                           (arm >= 0 ? std::string(arm_names[arm]) + " arm at '" + *endpoints[arm] + "'" : "starting Ice") +
                           ": " + describe(e));
  }
  return std::unique_ptr<KinovaArmServers>(new KinovaArmServers(std::move(impl)));
}

KinovaArmServers::~KinovaArmServers() = default;

void KinovaArmServers::publish(const DualJointState<7>& state) {
  const auto since_epoch = std::chrono::system_clock::now().time_since_epoch();
  const auto stamp_ms = std::chrono::duration_cast<std::chrono::milliseconds>(since_epoch).count();
  for (int arm = 0; arm < 2; ++arm) {
    const Vec7& q = arm == 0 ? state.q_left : state.q_right;
    const Vec7& qd = arm == 0 ? state.qd_left : state.qd_right;
    Impl::Arm& a = impl_->arms[arm];
    const std::lock_guard lock(a.mutex);
    a.joints.joints.resize(arm_joints);
    for (int j = 0; j < arm_joints; ++j) {
      RoboCompKinovaArm::TJoint& joint = a.joints.joints[static_cast<std::size_t>(j)];
      joint.id = j;
      joint.angle = static_cast<float>(q[j] / to_rad(impl_->config.units.angles));
      joint.velocity = static_cast<float>(qd[j] / to_rad(impl_->config.units.angles));
    }
    a.joints.timestamp = stamp_ms;
  }
}

void KinovaArmServers::commands(clock::time_point now, Vec7& qd_left, Vec7& qd_right) {
  const auto timeout = std::chrono::duration_cast<clock::duration>(
      std::chrono::duration<double, std::milli>(impl_->config.served_command_timeout_ms));
  Vec7* out[2] = {&qd_left, &qd_right};
  for (int arm = 0; arm < 2; ++arm) {
    Impl::Arm& a = impl_->arms[arm];
    bool newly_timed_out = false;
    {
      const std::lock_guard lock(a.mutex);
      const bool live = a.have_command && now - a.last_command <= timeout;
      *out[arm] = live ? a.qd : Vec7::Zero();  // no command lately: the arm's own watchdog stops it
      newly_timed_out = a.have_command && !live && !a.timed_out;
      a.timed_out = a.have_command && !live;
    }
    if (newly_timed_out)
      impl_->note(std::string(arm_names[arm]) + " arm: no command for " +
                  std::to_string(static_cast<int>(impl_->config.served_command_timeout_ms)) + " ms: the arm stops");
  }
}

bool KinovaArmServers::last_command(Side side, Vec7& qd, clock::time_point& first_received_at) const {
  const Impl::Arm& a = impl_->arms[side == Side::left ? 0 : 1];
  const std::lock_guard lock(a.mutex);
  qd = a.qd;
  first_received_at = a.value_since;
  return a.have_command;
}

double KinovaArmServers::gripper(Side side) const {
  const Impl::Arm& a = impl_->arms[side == Side::left ? 0 : 1];
  const std::lock_guard lock(a.mutex);
  return a.gripper;
}

void KinovaArmServers::take_notes(std::vector<std::string>& notes) {
  const std::lock_guard lock(impl_->notes_mutex);
  for (std::string& n : impl_->notes) notes.push_back(std::move(n));
  impl_->notes.clear();
}
std::uint64_t KinovaArmServers::commands_served() const noexcept { return impl_->served.load(); }
std::uint64_t KinovaArmServers::commands_refused() const noexcept { return impl_->refused.load(); }

}  // namespace duet::ice
