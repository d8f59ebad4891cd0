// One Kinova arm as the reference system's RoboComp components serve it
// (one component per arm), written for duet from the published interface:
// the module, the types and the order of their fields are what the wire
// carries, so they match the reference system's exactly.
//
// Units differ between RoboComp's Kinova components (examples/ice/README.md):
// joint angles are reported in degrees, in [0, 360) as Kortex gives them;
// joint speeds are rad/s for the 2024 C++ component and deg/s for the older
// Python one. TJoints.timestamp is in milliseconds since the Unix epoch;
// joints are in the arm's own order (actuator 1 … 7 as ids 0 … 6).
#pragma once

module RoboCompKinovaArm
{
    enum ArmJoints { base, shoulderOne, shoulderTwo, elbowOne, elbowTwo, wristOne, wristTwo };

    struct TPose
    {
        float x;
        float y;
        float z;
        float rx;
        float ry;
        float rz;
        float qta;
        float qtb;
        float qtc;
        float qtd;
        string parent;
    };

    struct TAxis
    {
        float x;
        float y;
        float z;
    };

    struct TToolInfo
    {
        TAxis pose;
        TAxis poseTheta;
        TAxis twistLinear;
        TAxis twistAngular;
        TAxis externalWrenchTorce;
        TAxis externalWrenchTorque;
    };

    struct TGripper
    {
        float opening;
        float lforce;
        float ltipforce;
        float rforce;
        float rtipforce;
        float distance;
    };

    struct TJoint
    {
        int id;
        float angle;
        float velocity;
        float torque;
        float current;
        float voltage;
        float motorTemperature;
        float coreTemperature;
    };
    sequence<TJoint> TJointSeq;

    struct TJoints
    {
        TJointSeq joints;
        long timestamp;
    };

    sequence<float> Speeds;
    struct TJointSpeeds
    {
        Speeds jointSpeeds;
    };

    sequence<float> Angles;
    struct TJointAngles
    {
        Angles jointAngles;
    };

    interface KinovaArm
    {
        bool closeGripper();
        TPose getCenterOfTool(ArmJoints referencedTo);
        TGripper getGripperState();
        TJoints getJointsState();
        TToolInfo getToolInfo();
        void moveJointsWithAngle(TJointAngles angles);
        void moveJointsWithSpeed(TJointSpeeds speeds);
        void openGripper();
        void setCenterOfTool(TPose pose, ArmJoints referencedTo);
    };
};
