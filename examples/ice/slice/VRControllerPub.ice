// The reference system's VR front-end stream (RoboComp, IceStorm topic
// "VRControllerPub"), written for duet from the published interface: the
// module, the types and the order of their fields are what the wire
// carries, so they match the reference system's exactly.
//
// Units as the front-end sends them: positions in millimetres (Unreal's
// centimetres times 10), rx, ry, rz in radians, the quaternion (qrx, qry,
// qrz, qrw) in Unreal's left-handed frame (x forward, y right, z up).
// examples/ice/vr_message.hpp converts to duet's units and frame.
#pragma once

module RoboCompVRControllerPub
{
    struct Pose
    {
        float x;
        float y;
        float z;
        float rx;
        float ry;
        float rz;
        float qrx;
        float qry;
        float qrz;
        float qrw;
    };

    struct Controller
    {
        float trigger;
        float grab;
        float x;
        float y;
        float thumbstickCapTouch;
        bool aButton;
        float aButtonCapTouch;
        bool bButton;
        float bButtonCapTouch;
    };

    struct Haptic
    {
        float intensity;
        float frequency;
    };

    interface VRControllerPub
    {
        void sendControllers(Controller left, Controller right);
        void sendHaptics(Haptic left, Haptic right);
        void sendPoses(Pose head, Pose left, Pose right);
    };
};
